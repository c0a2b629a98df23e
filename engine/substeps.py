"""What happens to the state after the Runge-Kutta step, in order: walls, the skeleton's
porosity flux (two phases, SPH-FD), interaction drag, velocity mixing, pore pressure,
smoothing length, leaving the terrain, entrainment.

Each sub-step is ``step(P, rhs0, inc, dt)``: ``P`` already holds the new positions and
velocities, ``rhs0`` is stage 1 of the step (the state at its start), ``inc`` the
step's increment (``x0`` the positions at the start, ``dH`` the depth change). ``pipeline``
chooses the ones a scene needs once, before the time loop, so a run does only what its
model requires (as a solver table picks its source step once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from engine import sph

# engine.twophase (and the drag laws of engine.interaction) and engine.fd_column are imported by
# the steps that use them: a one-phase or a dry run does not load their kernels (the process floor)


@dataclass
class Increment:
    x0: np.ndarray  # (N, 2) positions at the start of the step
    dH: np.ndarray  # (N,) vertical depth change over the step (continuity)
    v0: np.ndarray | None = None  # (N, 2) velocities at the start of the step (the drag's forcing)


@njit(cache=True, nogil=True)
def cosine_update(pb, hn, dH, cos, gp, c_v, rho_b, rho_w, drained, dt, phase_mask, out):
    """Quarter-cosine pore pressure (eq. 4.63), integrated exactly over dt:
    d(dp_b)/dt = rho' g_p dH/dt - beta dp_b,  beta = pi^2 c_v / (4 h^2); 0 where
    ``phase_mask`` is 0 (fluid nodes of a two-phase run). The time loop passes ``dH = 0``:
    the height source is applied at each accepted state by ``OverburdenLoad`` (the rate of
    the load ``g_n h``), so this step is the decay alone."""
    for i in range(pb.shape[0]):
        hn_i = hn[i]
        if hn_i <= 1e-9 or phase_mask[i] == 0:
            out[i] = 0.0
            continue
        if drained[i]:
            # a permeable base drains the whole column in this model (thesis 5.2)
            out[i] = -rho_w * gp[i] / cos[i] * hn_i if cos[i] > 0 else 0.0
            continue
        src = rho_b * gp[i] * dH[i]
        beta = math.pi * math.pi * c_v / (4.0 * hn_i * hn_i)
        z = beta * dt
        if z < 1e-12:
            out[i] = pb[i] + src
        else:
            e = math.exp(-z)
            out[i] = pb[i] * e + src * (1.0 - e) / z


def phase_volumes(P, mask: np.ndarray) -> tuple[float, float]:
    """(volume of phase 0, of phase 1) of the nodes in mask (one phase: all in the first)."""
    if P.phase is None:
        return (float(P.vol[mask].sum()), 0.0)
    return (float(P.vol[mask & (P.phase == 0)].sum()), float(P.vol[mask & (P.phase == 1)].sum()))


class Walls:
    """Nodes that crossed a wall within the step are put back (no flow through walls)."""

    def __init__(self, walls):
        self.walls = walls

    def __call__(self, P, rhs0, inc, dt):
        sph.enforce_walls(inc.x0, P.x, P.v, P.active, self.walls)


class Drag:
    """Interaction drag between the phases, exact over dt, pairwise and conservative
    (engine/twophase.py), at the step's new positions; ``last_impulse`` is the net momentum
    exchanged (round-off) for diagnostics. The pairs relax their local relative velocity (the
    velocity gradients' offset taken out, ``twophase.drag_exchange``: 1D each node's own
    phase's gradient, 2D the solid phase's field's with three guards), in 1D and 2D:
    without it a locked drag diffuses the velocity once per step (docs/accuracy-vs-cost.md)."""

    def __init__(self, model, phys, num):
        self.model = model
        self.phys = phys
        self.num = num
        n = model.n
        self.rho_a = np.where(model.phase == 0, phys.rho_s, phys.rho_w)
        self.k_tot = np.zeros(n)
        self.cnt = np.zeros(n, np.int64)
        self.F_tot = np.zeros(n)
        self.F_max = np.zeros(n)
        self.dv = np.zeros((n, 2))
        self.imp = np.zeros((n, 2))
        self.G = np.zeros((n, 2, 2))  # own-phase velocity gradients (the pairs' local relative velocity)
        self.limit = num.dim == 2  # drag_exchange's offset limit |Gbar d| <= |v_j - v_i|
        # velocity_gradient's edge guard (2D only): G = 0 where the own-phase neighbours are one-sided
        from engine.twophase import LSQ_EDGE_MAX

        self.edge = LSQ_EDGE_MAX if num.dim == 2 else 0.0
        # the field whose gradient carries the pairs' offset (velocity_gradient's carrier): in 2D the
        # solid phase's (phase 0) at both nodes of a pair, so the phases' slip never enters it; 1D
        # each node's own phase
        self.carrier = 0 if num.dim == 2 else -1
        self.cap = -1
        self.last_impulse = 0.0

    def reorder(self, perm):
        self.rho_a = self.rho_a[perm]

    def __call__(self, P, rhs0, inc, dt):
        m, phys, num = self.model, self.phys, self.num
        nl = m.nl
        nl.ensure(P.x, P.v, P.hsm, P.active)
        if nl.n_pairs > self.cap:
            self.cap = int(nl.n_pairs * 1.25) + 16
            self.pj = np.zeros(self.cap, np.int32)
            self.k_pair = np.zeros(self.cap)
        n = P.n
        area = np.where(P.H > 0, P.vol / np.maximum(P.H, 1e-300), 0.0)  # plan area of a node
        mass = self.rho_a * P.vol
        from engine import twophase

        twophase.drag_totals(P.x, area, rhs0.H_mix, rhs0.por, P.hsm, P.phase, P.active, n, num.kernel_id,
                             num.dim, phys.drag_law, phys.drag_params, num.kernel_scale, nl.off, nl.nbr,
                             self.k_tot, self.pj, self.k_pair, self.cnt)
        twophase.drag_fractions(mass, P.active, n, self.k_tot, dt, nl.off, self.pj, self.k_pair, self.cnt, self.F_tot)
        twophase.drag_fmax(P.active, n, self.k_tot, self.F_tot, nl.off, self.pj, self.cnt, self.F_max)
        v0 = inc.v0 if inc is not None else None
        forced = v0 is not None and v0.shape == P.v.shape
        # the pairs' local relative velocity w_ij = v_j - v_i - Gbar_ij (x_j - x_i) (thesis eq. 3.174's
        # drag acts on the relative velocity at one point); in 2D with velocity_gradient's guard
        # (G = 0 where the own-phase neighbours lie nearly on a line or are one-sided: a front, an
        # edge, where the fit would take the phases' slip for a gradient) and drag_exchange's limit
        # |Gbar_ij (x_j - x_i)| <= |v_j - v_i| (self.limit, 2D only: 1D needs no limit and stays as it was)
        twophase.velocity_gradient(P.x, P.v, P.hsm, P.phase, P.active, n, num.kernel_id, num.dim, nl.off,
                                   nl.nbr, self.G, self.edge, self.carrier)
        twophase.drag_exchange(P.x, P.v, v0 if forced else P.v, forced, self.G, self.limit, mass, P.active, n,
                               self.k_tot, self.F_tot, self.F_max, dt, nl.off, self.pj,
                               self.k_pair, self.cnt, self.dv, self.imp)
        P.v += self.dv
        if num.dim == 1:
            P.v[:, 1] = 0.0
        self.last_impulse = float(np.abs(self.imp.sum(axis=0)).max())


class VelocityMixing:
    """The optional lateral momentum exchange (``numerics.velocity_mixing`` = c_lat > 0): each
    node's plan velocity relaxes toward the kernel-weighted mean of its neighbours', implicitly
    over dt (``sph.mix_velocities``), at the step's new positions; operator-split, first order
    in dt, like the sub-step of AvaFrame com1DFA's artificial viscosity it reproduces."""

    def __init__(self, model, num):
        self.model = model
        self.c_lat = num.velocity_mixing
        self.kernel_id = num.kernel_id
        self.dim = num.dim
        self.out = np.zeros((model.n, 2))

    def __call__(self, P, rhs0, inc, dt):
        m = self.model
        nl = m.nl
        nl.ensure(P.x, P.v, P.hsm, P.active)
        sph.mix_velocities(P.x, P.v, P.vol, P.H, P.hsm, P.active, m.phase, P.n, self.kernel_id, self.dim,
                           self.c_lat, dt, nl.off, nl.nbr, self.out)
        P.v[:] = self.out
        if self.dim == 1:
            P.v[:, 1] = 0.0


class Lagged:
    """A per-node field as it was one step ago (the pore models' overburden load of the
    previous accepted state, ``OverburdenLoad``)."""

    def __init__(self):
        self.prev = None

    def swap(self, cur: np.ndarray) -> np.ndarray:
        """The value of the previous step (``cur`` itself at the first); keeps ``cur``."""
        prev = self.prev if self.prev is not None else cur
        self.prev = cur.copy()
        return prev

    def reorder(self, perm):
        if self.prev is not None:
            self.prev = self.prev[perm]


# Depth average of the quarter-cosine profile over its basal value, 2 / pi (eq. 4.56).
COSINE_MEAN = 2.0 / math.pi


def column_mean(p: np.ndarray) -> np.ndarray:
    """Depth average of each FD column (N, nz) over zeta in [0, 1], by the trapezoidal rule:
    the depth-averaged excess of the depth-integrated pressures (thesis eq. 3.164-3.169)."""
    return (p.sum(axis=1) - 0.5 * (p[:, 0] + p[:, -1])) / (p.shape[1] - 1)


def overburden(rhs0, two_phase: bool) -> np.ndarray:
    """The load ``g cos(theta) h`` (m2/s2) of the column a node's pore pressure lives in, at an
    accepted state: one phase the node's normal depth, two phases the mixture's
    ``H_mix cos(theta)``. It is the thesis's ``sigma_3 = rho' b3 h`` over ``rho'`` (eq. 3.189,
    which neglects the centrifugal term ``v^2 / R``: the centripetal part of ``g_n`` loads the
    grain contacts in the basal laws, not the pore fluid), and ``p_rel = p_b / (rho' g cos(theta)
    h)`` (eq. 5.3, ``p' = rho' g h``) is the basal excess over ``rho'`` times it
    (``solver._snapshot_at``, ``Recorder.step``)."""
    hn = rhs0.H_mix * rhs0.cos if two_phase else rhs0.hn
    return rhs0.gl * hn


def undrained_load(p: np.ndarray, dp: np.ndarray, to_zero: bool = True) -> np.ndarray:
    """The excess ``p`` after an undrained change ``dp = rho' dL (1 - zeta)`` of its load
    (docs/pore-pressure-bounds.md). Loading (``dp > 0``) is eq. 4.53 / 4.63 as the thesis
    writes it: the fluid takes the whole increment, so ``p_rel`` rises toward 1, never above.
    Unloading (``dp < 0``) takes the excess down by the same amount while the fluid carries one,
    but not below zero: once the fluid is back at hydrostatic the rest of the unloading comes
    off the grain contacts, whose normal stress is then the buoyant weight of the thinner column
    (``p_rel = 0``); the height term does not put the water into suction (a dilating skeleton
    does, by the porosity term of eq. 4.53). An excess already below zero (a drained base, the
    porosity term) is left as it is by an unloading. ``to_zero = False``
    (``pore_pressure.unloading = "terzaghi"``): ``p + dp`` both ways, eq. 4.63 taken literally."""
    new = p + dp
    if not to_zero:
        return new
    return np.where(dp < 0.0, np.where(p > 0.0, np.maximum(new, 0.0), p), new)


class OverburdenLoad:
    """Base of the pore models (``CosinePore``, ``FdPore``): the height source of eq. 4.53 (first term) and 4.63, applied at every accepted state.

    The effective stress at the normalized depth ``zeta`` of a column is ``rho' g cos(theta) h
    (1 - zeta)`` (eq. 3.189 and 4.51, ``-b3 = g cos(theta)``: the thesis neglects the centrifugal
    term there, while the basal laws keep it in ``g_n``); undrained (the fluid takes every increase
    of the load, eq. 3.189-3.195, and sheds a decrease down to zero excess, ``undrained_load``) the
    excess changes by ``rho' d(g cos(theta) h) (1 - zeta)``, the
    thesis's ``rho' g dh (1 - zeta)`` with the slope's change along the path. The change is taken between two accepted states, from the load of the depth
    the basal laws and ``p_rel`` use (the kernel summation, ``overburden``), not from the
    continuity rate integrated: so an undrained column keeps its ``p_rel`` exactly, thickening
    raises it toward 1, never above, and thinning lowers it toward 0, never below. (Before: ``rho' g_n dh`` with the continuity
    increment and ``p_rel`` over ``g_n h``: the integrated rate and the summation depth drift
    apart, and ``g_n`` swings with the curvature at speed, so ``p_rel`` of an undrained liquefied
    start on the Johnsons Landing-like scene wandered from 1 to -34 and 185.)
    Applied after the evaluation of a step's first stage and before its outputs, so the
    outputs and the later stages see the excess of the current load; the pore sub-step after
    the stages then drains it (decay, diffusion, the porosity term, a drained base).
    At the first accepted state the release's excess, set from the release thickness
    (``p_rel rho' g cos(theta) h0``), is rescaled to the load of the engine's own depth there,
    so ``p_rel`` at t = 0 is the release's at every node; else the few per cent by which the
    summation depth differs from the release thickness at the edges is a fixed offset of the
    excess that a node thinning to a tenth of its depth shows ten-fold in ``p_rel``.
    The loop calls ``load`` (``solver._simulate``)."""

    def init_load(self, phys, P, two_phase: bool):
        self.load_g = phys.g
        # the mixture's vertical release depth: a solid node holds (1 - n0) of it
        self.load_H0 = P.H / (1.0 - phys.por0) if two_phase else P.H.copy()
        self.load_rho_b = phys.rho_b
        self.load_two = two_phase
        self.load_mask = (P.phase == 0).astype(np.float64) if two_phase else np.ones(P.n)
        self.load_lag = Lagged()
        self.load_shape = 1.0 - np.linspace(0.0, 1.0, phys.nz)  # 1 - zeta on an FD column
        self.load_to_zero = phys.unload_to_zero

    def reorder_load(self, perm):
        self.load_mask = self.load_mask[perm]
        self.load_lag.reorder(perm)
        if self.load_H0 is not None:
            self.load_H0 = self.load_H0[perm]

    def load(self, P, rhs0):
        """Add ``rho' (L - L_prev) (1 - zeta)`` (``L = g_n h``, ``overburden``) to the excess."""
        L = overburden(rhs0, self.load_two)
        if self.load_H0 is not None:
            # first accepted state, at the release: its load is g cos^2 H0
            L_rel = self.load_g * rhs0.cos * rhs0.cos * self.load_H0
            scale = np.where(L_rel > 0.0, L / np.where(L_rel > 0.0, L_rel, 1.0), 1.0)
            self.load_H0 = None
            if P.p is not None:
                P.p *= scale[:, None]
                P.pb = P.p[:, 0].copy()
            else:
                P.pb = P.pb * scale
        d = self.load_rho_b * (L - self.load_lag.swap(L)) * self.load_mask * P.active
        if P.p is not None:
            P.p = undrained_load(P.p, d[:, None] * self.load_shape[None, :], self.load_to_zero)
            P.pb = P.p[:, 0].copy()
        else:
            P.pb = undrained_load(P.pb, d, self.load_to_zero)
        if self.load_two:
            self.depth_mean(P, rhs0)

    def depth_mean(self, P, rhs0):
        """Two phases: ``P.pbar``, the depth-averaged excess the phase pressures carry."""


class CosinePore(OverburdenLoad):
    """Quarter-cosine basal excess pore pressure (eq. 4.63): its decay over a step, exact; the
    height source is ``OverburdenLoad``'s. One phase: the node's own depth; two phases: the
    mixture depth at the solid nodes."""

    def __init__(self, phys, P, two_phase: bool):
        self.init_load(phys, P, two_phase)
        self.phys = phys
        self.two = two_phase
        self.mask = (P.phase == 0).astype(np.int8) if two_phase else np.ones(P.n, np.int8)
        self.out = np.zeros(P.n)
        self.zeros = np.zeros(P.n)
        if two_phase:
            P.pbar = COSINE_MEAN * P.pb

    def reorder(self, perm):
        self.mask = self.mask[perm]
        self.reorder_load(perm)

    def __call__(self, P, rhs0, inc, dt):
        ph = self.phys
        hn = rhs0.H_mix * rhs0.cos if self.two else rhs0.hn
        cosine_update(P.pb, hn, self.zeros, rhs0.cos, rhs0.gp, ph.c_v, ph.rho_b, ph.rho_w, rhs0.drained, dt,
                      self.mask, self.out)
        P.pb, self.out = self.out, P.pb
        if self.two:
            self.depth_mean(P, rhs0)

    def depth_mean(self, P, rhs0):
        # a drained column holds the linear excess -rho_w g (h - z): mean half its base
        P.pbar = np.where(rhs0.drained, 0.5, COSINE_MEAN) * P.pb


class PorosityFlux:
    """Two phases, SPH-FD with the porosity term: the skeleton's porosity rate of the step
    (``twophase.porosity_rate``), taken before the drag acts on the step's velocities, times
    the mean over the step of the relative velocity's exact decay under the drag
    (``twophase.step_mean_factor``): the fluid moves through the skeleton by ``w tau (1 -
    exp(-dt/tau))`` within a step, not ``w dt``. A loose drag keeps the whole rate; a drag whose
    relaxation time is far below the step (the phases lock) leaves ``tau / dt`` of it, so the
    interpolation noise of ``w`` is not multiplied by E_m into the pore pressure.
    ``FdPore.porosity_change`` reads ``rate``."""

    def __init__(self, model, phys, num):
        self.model, self.phys, self.num = model, phys, num
        n = model.n
        self.w = np.zeros((n, 2))
        self.rate = np.zeros(n)
        self.factor = np.ones(n)

    def __call__(self, P, rhs0, inc, dt):
        m, num, phys = self.model, self.num, self.phys
        nl = m.nl
        nl.ensure(P.x, P.v, P.hsm, P.active)
        from engine import twophase

        twophase.porosity_rate(P.x, P.v, P.vol, P.hsm, P.phase, P.active, P.n, rhs0.H_mix, rhs0.por,
                               num.kernel_id, num.dim, num.kernel_scale, nl.off, nl.nbr, self.w, self.rate)
        if phys.drag_law >= 0:
            twophase.step_mean_factor(rhs0.por, P.phase, P.active, phys.drag_law, phys.drag_params, phys.rho_s,
                                      phys.rho_w, dt, self.factor)
            self.rate *= self.factor


class FdPore(OverburdenLoad):
    """SPH-FD: a 1D finite-difference column of excess pore pressure per node (eq. 4.53),
    its base feeding the basal laws. Two phases: on the solid nodes, over the mixture depth
    (lagged by one step) and with the porosity change of the skeleton by the fluid's flux
    through it (``porosity_change``)."""

    def __init__(self, phys, P, two_phase: bool, flux: PorosityFlux | None = None):
        self.phys = phys
        self.two = two_phase
        self.flux = flux  # two phases with the porosity term: its rate of the step
        n = P.n
        if P.p is None:
            P.p = np.zeros((n, phys.nz))
            from engine import fd_column

            fd_column.init_column(P.pb, phys.nz, phys.fd_init, P.p)
        if two_phase:
            P.pbar = column_mean(P.p)
        self.out = np.empty_like(P.p)
        self.c_v = np.full(n, phys.c_v)
        self.E_m = np.full(n, phys.E_m)
        self.zeros = np.zeros(n)
        self.fluid = (P.phase != 0) if two_phase else None
        self.init_load(phys, P, two_phase)

    def reorder(self, perm):
        self.c_v, self.E_m = self.c_v[perm], self.E_m[perm]
        if self.fluid is not None:
            self.fluid = self.fluid[perm]
        self.reorder_load(perm)

    def porosity_change(self, P, rhs0, dt):
        """(n at the start of the step, n at its end) at the solid nodes: the porosity moves
        only by the fluid's flux through the skeleton (``PorosityFlux``, before the drag)."""
        por0 = np.clip(rhs0.por, 0.0, 0.999)
        if self.flux is None:
            return por0, por0
        return por0, np.clip(por0 + dt * self.flux.rate, 0.0, 0.999)

    def __call__(self, P, rhs0, inc, dt):
        ph = self.phys
        # the height source is OverburdenLoad's (applied at the accepted state): here the
        # column diffuses over its current depth (hn_old = hn_new) with the porosity term
        if self.two:
            hn = rhs0.H_mix * rhs0.cos
            por_old, por_new = self.porosity_change(P, rhs0, dt)
        else:
            hn = rhs0.hn
            por_old = por_new = self.zeros
        from engine import fd_column

        fd_column.fd_step(P.p, hn, hn, por_old, por_new, self.c_v, self.E_m, ph.rho_b * rhs0.gn,
                          ph.rho_w * rhs0.gn, rhs0.drained, dt, ph.fd_scheme, ph.fd_theta, self.out)
        if self.two:
            self.out[self.fluid] = 0.0
        P.p, self.out = self.out, P.p
        P.pb = P.p[:, 0].copy()
        if self.two:
            self.depth_mean(P, rhs0)

    def depth_mean(self, P, rhs0):
        P.pbar = column_mean(P.p)


class Smoothing:
    """Variable smoothing length with the depth: Monaghan (eq. 4.77) or Benz (eq. 4.78-4.79),
    kept within [0.5, hsm_max_factor] of its initial value."""

    def __init__(self, num, P):
        self.kind = num.smoothing
        self.dim = num.dim
        self.hsm0 = P.hsm.copy()
        self.kmon = self.hsm0 / np.maximum(P.vol / np.maximum(P.H, 1e-12), 1e-300) ** (1.0 / num.dim)
        self.hsm_lo = 0.5 * self.hsm0
        self.hsm_hi = num.hsm_max_factor * self.hsm0

    def reorder(self, perm):
        arrays = (self.hsm0, self.kmon, self.hsm_lo, self.hsm_hi)
        self.hsm0, self.kmon, self.hsm_lo, self.hsm_hi = (a[perm] for a in arrays)

    def __call__(self, P, rhs0, inc, dt):
        if self.kind == "monaghan":
            H_new = np.maximum(P.H + inc.dH, 1e-12)
            h = self.kmon * (P.vol / H_new) ** (1.0 / self.dim)
        else:
            ratio = np.maximum(1.0 + inc.dH / np.maximum(P.H, 1e-12), 1e-3)
            h = P.hsm * ratio ** (-1.0 / self.dim)
        # np.clip's values (NaN kept) without its wrapper's cost; a new array each step: the peak
        # rasters' second thread may still read the last one (``Recorder.step``)
        np.maximum(h, self.hsm_lo, out=h)
        P.hsm = np.minimum(h, self.hsm_hi, out=h)


_NO_MASK = np.zeros((1, 1), np.bool_)


@njit(cache=True, nogil=True)
def nodes_inside(x, active, xl, xr, yl, yr, two_d, mask, has_mask, x0, y0, dx, dy, out):
    """Whether each node is on the terrain, into ``out`` (within the DTM's extent [xl, xr] x [yl, yr],
    the y bounds in 2D only, and, with ``has_mask``, off the nodata cells: the nearest cell,
    ``rint((x - x0) / dx)`` clipped to the raster, as ``Terrain.nearest_cell``); returns whether
    an active node is outside (one pass, no arrays made)."""
    ny, nx = mask.shape
    any_out = False
    for i in range(x.shape[0]):
        px = x[i, 0]
        py = x[i, 1]
        ok = px >= xl and px <= xr
        if two_d:
            ok = ok and py >= yl and py <= yr
        if ok and has_mask:
            ix = min(max(np.int64(np.rint((px - x0) / dx)), 0), nx - 1)
            iy = min(max(np.int64(np.rint((py - y0) / dy)), 0), ny - 1) if ny > 1 else 0
            ok = not mask[iy, ix]
        out[i] = ok
        if active[i] and not ok:
            any_out = True
    return any_out


class LeaveDomain:
    """Nodes that leave the terrain (or reach its nodata) become inactive; their volume is
    counted in ``volume_out``."""

    EDGES = ("west", "east", "south", "north", "nodata")

    def __init__(self, terrain):
        self.terrain = terrain
        self._inside = None
        self._mask_of, self._has_mask = False, False  # the nodata mask last tested and whether it has a cell
        self.volume_out = 0.0
        self.volume_out_phase = [0.0, 0.0]  # (solid or mixture, fluid)
        self.by_edge = {e: [0.0, 0] for e in self.EDGES}  # volume (m3), nodes

    def __call__(self, P, rhs0, inc, dt):
        ter = self.terrain
        if self._inside is None or self._inside.shape[0] != P.n:
            self._inside = np.empty(P.n, np.bool_)
        mask = ter.nodata_mask
        has_mask = mask is not None and bool(mask.any()) if mask is not self._mask_of else self._has_mask
        self._mask_of, self._has_mask = mask, has_mask  # the raster's test once, not every step
        x0, x1, y0, y1 = ter.extent()
        if not nodes_inside(P.x, P.active, x0, x1, y0, y1, ter.z.shape[0] > 1, mask if has_mask else _NO_MASK,
                            has_mask, ter.x0, ter.y0, ter.dx, ter.dy, self._inside):
            return
        inside = self._inside.copy()
        gone = P.active & ~inside
        if gone.any():
            self._count_edges(P, gone)
            self.volume_out += float(P.vol[gone].sum())
            for ph, total in enumerate(phase_volumes(P, gone)):
                self.volume_out_phase[ph] += total
            P.active = P.active & inside
            P.v[gone] = 0.0


    def _count_edges(self, P, gone):
        """Which edge of the DTM (or a nodata hole) the leaving nodes crossed."""
        x0, x1, y0, y1 = self.terrain.extent()
        two_d = self.terrain.z.shape[0] > 1
        for i in np.nonzero(gone)[0]:
            px, py = P.x[i]
            if px < x0:
                e = "west"
            elif px > x1:
                e = "east"
            elif two_d and py < y0:
                e = "south"
            elif two_d and py > y1:
                e = "north"
            else:
                e = "nodata"
            rec = self.by_edge[e]
            rec[0] += float(P.vol[i])
            rec[1] += 1

    def losses(self) -> list[dict]:
        """What left, per edge: [{"edge", "volume_m3", "nodes"}] (edges with none omitted)."""
        return [{"edge": e, "volume_m3": v, "nodes": k} for e, (v, k) in self.by_edge.items() if k]


class EntrainmentStep:
    """Bed entrainment with terrain update (engine/erosion.py)."""

    def __init__(self, entrainment):
        self.entrainment = entrainment

    def __call__(self, P, rhs0, inc, dt):
        self.entrainment(P, rhs0, dt)


def pipeline(model, P, phys, num, terrain, walls, entrainment=None) -> list:
    """The sub-steps a scene needs, in their order."""
    steps: list = []
    if walls.shape[0]:
        steps.append(Walls(walls))
    flux = None
    if phys.pore_model == "fd" and model.two_phase and phys.fd_porosity:
        flux = PorosityFlux(model, phys, num)  # before the drag: the step's relative velocities
        steps.append(flux)
    if model.two_phase and phys.drag_law >= 0:
        steps.append(Drag(model, phys, num))
    if num.velocity_mixing > 0.0:
        steps.append(VelocityMixing(model, num))
    if phys.pore_model == "cosine":
        steps.append(CosinePore(phys, P, model.two_phase))
    elif phys.pore_model == "fd":
        steps.append(FdPore(phys, P, model.two_phase, flux))
    if num.smoothing in ("monaghan", "benz"):
        steps.append(Smoothing(num, P))
    steps.append(LeaveDomain(terrain))
    if entrainment is not None:
        steps.append(EntrainmentStep(entrainment))
    return steps

