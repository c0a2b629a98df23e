"""One right-hand side (thesis 4.8): ghosts, neighbour list, gather passes, terrain and
friction, combine; one model object per kind (``Mixture``, ``TwoPhase``).

Plan coordinates ``x = (x1, x2)`` with the terrain ``Z(x)``; the state of node i is its
plan position, plan velocity ``v`` (the bed-parallel velocity is ``V = (v, v.gradZ)``),
volume ``vol``, vertical depth ``H`` and basal excess pore pressure. The particle is
constrained to the surface; with ``G = grad Z`` its plan acceleration is

    a = (I - G G^T / (1 + |G|^2)) [ -(g + v^T Hess(Z) v) G  + F_pressure ]   - f V/|V| (plan part)

so a mass on a plane of slope theta accelerates along the bed at ``g sin(theta)``, the
bed carries the normal acceleration ``g_n = (g + v^T Hess v) cos(theta)`` (gravity plus
the centripetal term of a curved path, thesis 2.3.6), and the depth-integrated pressure
is ``P = 1/2 g_p H^2`` with ``g_p = g_n cos(theta)`` (the along-bed pressure gradient
``-g cos(theta) dh/ds`` in normal depth ``h = H cos(theta)``). The centripetal term holds
for a bed that curves on a scale larger than the flow depth (the depth-integrated equations'
shallow ordering): the path's radius of curvature ``r_c = |V|^2 / (v^T Hess v cos(theta))`` is
taken no smaller than ``h``, so ``|v^T Hess v| <= |V|^2 / (H cos^2(theta))``. Below it (a DTM
step of a cell or two under a flow deeper than that) the term fed itself: speed raised
``v^T Hess v``, that raised ``g_p`` and the pressure gradient, that raised the speed
(tests/verification/test_curvature.py). Friction ``f = tau_B/(rho h)``
acts against V and is applied by the integrator's projection (never reverses a node).

A model is prepared once for a particle set (``prepare``: its ``Scratch`` arrays, one
``Rhs`` per Runge-Kutta stage, its Verlet list and its lagged Shepard weights); an evaluation
allocates nothing: it checks the neighbour list (rebuilt only when a pair could be missed),
mirrors the wall ghosts, runs the gather passes of ``engine/sph.py`` (one phase) or
``engine/twophase.py`` (two phases) and writes into the ``Rhs`` it is given.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from engine import sph
from engine.kernels import SUPPORT
from engine.neighbours import VerletList, mirror_ghosts
from engine.rheology import basal_tau
from engine.terrain import sample_point


# --------------------------------------------------------------------------- kernels
@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def terrain_friction(derivs, x0, y0, dx, dy, x, v, H, pb, active, g, curvature,
                     law_ids, params, rho_f, phase, buoy_H, rho_w, drained_grid,
                     gp, fg, f, hn, cos, speed, grad, gn, drained):
    """Per node: terrain slope and curvature, normal gravity, gravity force, friction.

    The basal law of node i is ``law_ids[phase[i]]`` with ``params[phase[i]]``; the friction
    deceleration is ``tau / (rho_f[phase] h)``. ``buoy_H`` is the (vertical) depth of pore
    water whose hydrostatic pressure unloads the grain contacts (two-phase solid nodes;
    zero otherwise): the law sees ``p_b + rho_w g_n buoy_H cos``.
    """
    n = x.shape[0]
    ny = derivs.shape[1]
    nx = derivs.shape[2]
    for i in prange(n):
        tmp = np.empty(6)
        if not active[i]:
            gp[i] = 0.0
            fg[i, 0] = 0.0
            fg[i, 1] = 0.0
            f[i] = 0.0
            hn[i] = 0.0
            cos[i] = 1.0
            speed[i] = 0.0
            grad[i, 0] = 0.0
            grad[i, 1] = 0.0
            gn[i] = g
            drained[i] = False
            continue
        px = x[i, 0]
        py = x[i, 1]
        sample_point(derivs, x0, y0, dx, dy, px, py, tmp)
        fx = (px - x0) / dx
        fy = (py - y0) / dy if ny > 1 else 0.0
        zx = tmp[1]
        zy = tmp[2]
        g2 = zx * zx + zy * zy
        cos_i = 1.0 / math.sqrt(1.0 + g2)
        vx = v[i, 0]
        vy = v[i, 1]
        vz = vx * zx + vy * zy
        curv = 0.0
        if curvature:
            curv = vx * vx * tmp[3] + 2.0 * vx * vy * tmp[4] + vy * vy * tmp[5]
            # shallow-flow limit: the path's radius of curvature r_c = |V|^2 / (curv cos) is
            # not below the normal depth h = H cos (a bed that turns within the flow depth is
            # a step the depth-integrated flow cannot follow), |curv| <= |V|^2 / (H cos^2)
            lim_den = H[i] * cos_i * cos_i
            if lim_den > 0.0:
                lim = (vx * vx + vy * vy + vz * vz) / lim_den
                if curv > lim:
                    curv = lim
                elif curv < -lim:
                    curv = -lim
        gn_i = (g + curv) * cos_i  # normal acceleration on the bed
        if gn_i < 0.0:
            gn_i = 0.0
        gn[i] = gn_i
        gp[i] = gn_i * cos_i
        fg[i, 0] = -(g + curv) * zx
        fg[i, 1] = -(g + curv) * zy
        hn_i = H[i] * cos_i
        hn[i] = hn_i
        cos[i] = cos_i
        speed_i = math.sqrt(vx * vx + vy * vy + vz * vz)
        speed[i] = speed_i
        grad[i, 0] = zx
        grad[i, 1] = zy
        # permeable zone: nearest cell of the drained raster
        jx = int(math.floor(fx + 0.5))
        jy = int(math.floor(fy + 0.5)) if ny > 1 else 0
        dr = False
        if drained_grid.shape[0] > 1 or drained_grid.shape[1] > 1:
            if 0 <= jx < nx and 0 <= jy < ny:
                dr = drained_grid[jy, jx] != 0
        drained[i] = dr
        if hn_i > 1e-9:
            ph = phase[i]
            pb_law = pb[i] + rho_w * gn_i * buoy_H[i] * cos_i
            tau = basal_tau(law_ids[ph], hn_i, speed_i, pb_law, gn_i / g, params[ph])
            f[i] = tau / (rho_f[ph] * hn_i)
        else:
            f[i] = 0.0


@njit(cache=True, nogil=True, fastmath=True)
def combine(acc_p, fg, grad, active, dim, out):
    """a = (I - G G^T/(1+|G|^2)) (F_pressure + F_gravity); in 1D the cross-slope part is 0."""
    for i in range(acc_p.shape[0]):
        if not active[i]:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            continue
        gx = acc_p[i, 0] + fg[i, 0]
        gy = acc_p[i, 1] + fg[i, 1]
        zx = grad[i, 0]
        zy = grad[i, 1]
        k = (zx * gx + zy * gy) / (1.0 + zx * zx + zy * zy)
        out[i, 0] = gx - k * zx
        out[i, 1] = 0.0 if dim == 1 else gy - k * zy


@njit(cache=True, nogil=True)
def fill_real(v, vol, hsm, Hsum_lag, active, n, v_ext, vol_ext, hsm_ext, inv_ext, active_ext):
    """The real nodes' part of the ghost-extended arrays, with the Shepard weights
    inv_j = M_j / H_j of the lagged plain summation (0 where it is 0)."""
    for i in range(n):
        v_ext[i, 0] = v[i, 0]
        v_ext[i, 1] = v[i, 1]
        vol_ext[i] = vol[i]
        hsm_ext[i] = hsm[i]
        active_ext[i] = active[i]
        inv_ext[i] = vol[i] / Hsum_lag[i] if Hsum_lag[i] > 0.0 else 0.0


def copy_ghosts(src, n, *arrays):
    """a[n + g] = a[src[g]] for each array (a ghost carries its node's values)."""
    ng = src.shape[0]
    for a in arrays:
        np.take(a, src, out=a[n:n + ng], mode="clip")  # clip: unbuffered, the indices are valid


@njit(cache=True, nogil=True, fastmath=True)
def wave_speed(gp, H_ext, n, src, gp_ext, cw_ext):
    """gp_ext, cw_ext over real nodes and ghosts: g_p and sqrt(g_p H) (a ghost takes its node's g_p)."""
    for i in range(n):
        gp_i = gp[i] if gp[i] > 0.0 else 0.0
        H_i = H_ext[i] if H_ext[i] > 0.0 else 0.0
        gp_ext[i] = gp[i]
        cw_ext[i] = math.sqrt(gp_i * H_i)
    for k in range(src.shape[0]):
        i = src[k]
        gp_i = gp[i] if gp[i] > 0.0 else 0.0
        H_i = H_ext[n + k] if H_ext[n + k] > 0.0 else 0.0
        gp_ext[n + k] = gp[i]
        cw_ext[n + k] = math.sqrt(gp_i * H_i)


# --------------------------------------------------------------------------- work arrays
class Rhs:
    """The outputs of one evaluation (one per Runge-Kutta stage; stage 1's are also read by
    the time step, the observer and the sub-steps)."""

    def __init__(self, n: int, a: np.ndarray, f: np.ndarray, dHdt: np.ndarray, two_phase: bool):
        self.a, self.f, self.dHdt = a, f, dHdt  # views into the integrator's stacked stages
        self.H = np.zeros(n)  # own-phase (Shepard) vertical depth
        self.Hsum = np.zeros(n)  # plain-summation depth (the next Shepard weights)
        self.gp = np.zeros(n)
        self.fg = np.zeros((n, 2))
        self.hn = np.zeros(n)  # normal depth h = H cos(theta)
        self.cos = np.ones(n)
        self.speed = np.zeros(n)
        self.grad = np.zeros((n, 2))
        self.gn = np.zeros(n)
        self.gl = np.zeros(n)  # g cos(theta): the normal gravity without the centripetal term
        self.drained = np.zeros(n, np.bool_)
        self.accp = np.zeros((n, 2))
        self.vrel = np.zeros(n)
        self.H_mix = self.H  # the mixture's depth (two phases: h_s + h_w at every node)
        self.por = None
        if two_phase:
            self.H_mix = np.zeros(n)
            self.por = np.zeros(n)
            self.H_oth = np.zeros(n)
            self.v_oth = np.zeros((n, 2))
            self.pbar_oth = np.zeros(n)
            self.pbar_mix = np.zeros(n)
            self.pb_solid = np.zeros(n)  # basal excess p_b at solid nodes, 0 at fluid nodes
            self.buoy = np.zeros(n)
            self.na = np.zeros(n)
            self.Pd = np.zeros(n)
            self.cw = np.zeros(n)
            self.coef = np.zeros(n)
            self.gradn = np.zeros((n, 2))
            self.tmp2 = np.zeros((n, 2))


class Scratch:
    """Arrays one evaluation uses and forgets: ghost-extended node arrays (grown when the
    number of ghosts grows), the kept pairs of the depth pass."""

    def __init__(self, n: int):
        self.n = n
        self.cap = -1
        self.cnt = np.zeros(n, np.int64)
        self.pcap = -1
        self.zeros = np.zeros(n)
        self.size_for(0)
        self.pairs_for(0)

    def size_for(self, ng: int):
        if self.n + ng <= self.cap:
            return
        m = self.n + (ng + max(ng // 4, 16) if ng else 0)  # room for a few more ghosts
        self.cap = m
        self.v_ext = np.zeros((m, 2))
        self.vol_ext = np.zeros(m)
        self.hsm_ext = np.ones(m)
        self.inv_ext = np.zeros(m)
        self.active_ext = np.zeros(m, np.bool_)
        self.H_ext = np.zeros(m)
        self.gp_ext = np.zeros(m)
        self.cw_ext = np.zeros(m)
        self.phase_ext = np.zeros(m, np.int8)
        self.pbar_ext = np.zeros(m)
        self.Pd_ext = np.zeros(m)
        self.na_ext = np.zeros(m)

    def pairs_for(self, npairs: int):
        if npairs <= self.pcap:
            return
        m = int(npairs * 1.25) + 16
        self.pcap = m
        self.pj = np.zeros(m, np.int32)
        self.pdx = np.zeros(m)
        self.pdy = np.zeros(m)
        self.pdw = np.zeros(m)


# --------------------------------------------------------------------------- models
class Mixture:
    """One phase: the mixture (or dry material) as one SPH node set."""

    two_phase = False

    def __init__(self, terrain, walls: np.ndarray, phys, num):
        self.terrain = terrain
        self.walls = np.ascontiguousarray(walls, dtype=np.float64).reshape(-1, 4)
        self.phys = phys
        self.num = num
        self.sup = SUPPORT[num.kernel_id]
        self.skin_factor = num.neighbour_skin
        self.drained = phys.drained if phys.drained is not None else np.zeros((1, 1), np.int8)

    def prepare(self, P, n_stages: int):
        """Allocate everything an evaluation needs for P (once per run)."""
        n = P.n
        self.n = n
        self.Ast = np.zeros((n_stages, n, 2))
        self.Fst = np.zeros((n_stages, n))
        self.Dst = np.zeros((n_stages, n))
        self.stages = [Rhs(n, self.Ast[k], self.Fst[k], self.Dst[k], self.two_phase) for k in range(n_stages)]
        self.scratch = Scratch(n)
        self.nl = VerletList(self.sup, self.skin_factor, self.walls)
        self.Hsum_lag = P.H.copy()  # the first evaluation weighs with the release depth
        self.law_ids, self.params2, self.rho_f = self.phys.laws()
        self.phase = P.phase_or_zeros()

    def reorder(self, perm: np.ndarray):
        """The nodes were reordered (``Particles.reorder``): the lagged weights follow and the
        neighbour list is rebuilt at the next evaluation."""
        self.Hsum_lag = np.ascontiguousarray(self.Hsum_lag[perm])
        self.phase = np.ascontiguousarray(self.phase[perm])
        self.nl.n = -1

    def support_pairs(self) -> tuple:
        """The pairs the last evaluation's depth pass kept (every active pair inside the kernel
        support, same phase in two-phase runs): ``(off, cnt, pj, pdx, pdy, sup)``, node i's at
        ``off[i] : off[i] + cnt[i]`` (``sph.depth``). Valid for the positions of that evaluation;
        the arrays are the scratch's own, overwritten by the next."""
        s = self.scratch
        return self.nl.off, s.cnt, s.pj, s.pdx, s.pdy, float(self.sup)

    def accept(self, P, rhs: Rhs):
        """Stage 1 of a step becomes the state: its depth, and its plain summation as the
        Shepard weights of the next evaluations (one pass, lagged)."""
        P.H[:] = rhs.H
        self.Hsum_lag[:] = rhs.Hsum

    def _terrain(self, P, x, v, pb, buoy, out: Rhs):
        """Slope, curvature, normal gravity and basal friction at (x, v) over out.H."""
        ter, phys = self.terrain, self.phys
        terrain_friction(ter.derivs, ter.x0, ter.y0, ter.dx, ter.dy, x, v, out.H, pb, P.active,
                         phys.g, phys.curvature, self.law_ids, self.params2, self.rho_f, self.phase,
                         buoy, phys.rho_w, self.drained,
                         out.gp, out.fg, out.f, out.hn, out.cos, out.speed, out.grad, out.gn, out.drained)
        np.multiply(out.cos, phys.g, out=out.gl)

    def _neighbours(self, P, x, v):
        s = self.scratch
        nl = self.nl
        nl.ensure(x, v, P.hsm, P.active)
        s.size_for(nl.ng)
        s.pairs_for(nl.n_pairs)
        n = P.n
        fill_real(v, P.vol, P.hsm, self.Hsum_lag, P.active, n, s.v_ext, s.vol_ext, s.hsm_ext, s.inv_ext, s.active_ext)
        if nl.ng:
            # ghost positions and velocities mirrored at this stage's positions
            x_ext = nl.x_ext
            x_ext[:n] = x
            mirror_ghosts(x, v, P.hsm, n, nl.src, nl.wid, self.walls, self.sup, x_ext, s.v_ext, s.active_ext)
            copy_ghosts(nl.src, n, s.vol_ext, s.hsm_ext, s.inv_ext)
            return x_ext
        return x

    def evaluate(self, P, x, v, out: Rhs):
        num = self.num
        s = self.scratch
        nl = self.nl
        n = P.n
        x_ext = self._neighbours(P, x, v)
        sph.depth(x_ext, s.vol_ext, s.inv_ext, s.hsm_ext, s.active_ext, n, num.kernel_id, num.dim, num.shepard, num.kernel_scale,
                  nl.off, nl.nbr, out.H, out.Hsum, s.cnt, s.pj, s.pdx, s.pdy, s.pdw)
        self._terrain(P, x, v, P.pb, s.zeros, out)
        s.H_ext[:n] = out.H
        if nl.ng:
            copy_ghosts(nl.src, n, s.H_ext)
        wave_speed(out.gp, s.H_ext, n, nl.src, s.gp_ext, s.cw_ext)
        sph.pressure_forces(s.v_ext, s.vol_ext, s.H_ext, s.hsm_ext, s.gp_ext, s.cw_ext, s.active_ext, n, num.alpha, nl.off, s.cnt,
                            s.pj, s.pdx, s.pdy, s.pdw, out.accp, out.dHdt, out.vrel)
        combine(out.accp, out.fg, out.grad, P.active, num.dim, out.a)
        return out


class TwoPhase(Mixture):
    """Solid and fluid SPH node sets in one array (``P.phase`` 0 / 1; engine/twophase.py)."""

    two_phase = True

    def prepare(self, P, n_stages: int):
        super().prepare(P, n_stages)
        self.phase = P.phase
        self.solid = (P.phase == 0).astype(np.float64)

    def reorder(self, perm: np.ndarray):
        super().reorder(perm)
        self.solid = np.ascontiguousarray(self.solid[perm])

    def evaluate(self, P, x, v, out: Rhs):
        num, phys = self.num, self.phys
        s = self.scratch
        nl = self.nl
        n = P.n
        x_ext = self._neighbours(P, x, v)
        s.phase_ext[:n] = P.phase
        # the phase pressures carry the depth-averaged excess (thesis eq. 3.164-3.169), the
        # basal laws the basal one (eq. 2.99)
        pbar = P.pbar if P.pbar is not None else P.pb
        s.pbar_ext[:n] = pbar
        if nl.ng:
            copy_ghosts(nl.src, n, s.pbar_ext, s.phase_ext)
        # two-phase runs only: a one-phase run does not load its kernels
        from engine import twophase

        twophase.depth2(x_ext, s.v_ext, s.vol_ext, s.inv_ext, s.hsm_ext, s.phase_ext, s.pbar_ext, s.active_ext, n, num.kernel_id, num.dim, num.shepard,
                        num.kernel_scale, nl.off, nl.nbr, out.H, out.Hsum, out.H_oth, out.v_oth, out.pbar_oth,
                        s.cnt, s.pj, s.pdx, s.pdy, s.pdw)
        twophase.fields2(out.H, out.H_oth, pbar, out.pbar_oth, P.phase, n, phys.por0, out.H_mix, out.por, out.pbar_mix,
                         out.buoy, out.na)
        # the grain contacts of a solid node see its basal pore pressure; a fluid node none
        np.multiply(P.pb, self.solid, out=out.pb_solid)
        self._terrain(P, x, v, out.pb_solid, out.buoy, out)
        twophase.pressure2(out.H, out.H_mix, out.por, out.pbar_mix, P.phase, out.gp, phys.rho_s, phys.rho_w, n,
                           out.Pd, out.cw, out.coef)
        s.H_ext[:n] = out.H
        s.Pd_ext[:n] = out.Pd
        s.na_ext[:n] = out.na
        s.cw_ext[:n] = out.cw
        if nl.ng:
            copy_ghosts(nl.src, n, s.H_ext, s.Pd_ext, s.na_ext, s.cw_ext)
        twophase.forces2(s.v_ext, s.vol_ext, s.H_ext, s.hsm_ext, s.Pd_ext, s.na_ext, s.active_ext, n, num.alpha, s.cw_ext, nl.off, s.cnt,
                         s.pj, s.pdx, s.pdy, s.pdw, out.accp, out.dHdt, out.vrel, out.gradn)
        add_interface(out.accp, out.coef, out.gradn, out.tmp2)
        combine(out.accp, out.fg, out.grad, P.active, num.dim, out.a)
        return out


def add_interface(accp, coef, gradn, tmp):
    """The interface term (1/2 rho_w g_p h^2 + dp_w h) grad(n_a) / (rho_a h_a)."""
    np.multiply(coef[:, None], gradn, out=tmp)
    accp += tmp


def model_for(P, terrain, walls, phys, num):
    """The model object of a particle set: ``TwoPhase`` where nodes carry a phase."""
    cls = TwoPhase if P.phase is not None else Mixture
    return cls(terrain, walls, phys, num)
