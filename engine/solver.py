"""One right-hand side and the time loop (thesis 4.8; MODEL.md sections 2, 5, 7).

Plan coordinates ``x = (x1, x2)`` with the terrain ``Z(x)``; the state of node i is its
plan position, plan velocity ``v`` (the bed-parallel velocity is ``V = (v, v.gradZ)``),
volume ``M``, vertical depth ``H`` and basal excess pore pressure. The particle is
constrained to the surface; with ``G = grad Z`` its plan acceleration is

    a = (I - G G^T / (1 + |G|^2)) [ -(g + v^T Hess(Z) v) G  + F_pressure ]   - f V/|V| (plan part)

so a mass on a plane of slope theta accelerates along the bed at ``g sin(theta)``, the
bed carries the normal acceleration ``g_n = (g + v^T Hess v) cos(theta)`` (gravity plus
the centripetal term of a curved path, section 2.3.6), and the depth-integrated pressure
is ``P = 1/2 g_p H^2`` with ``g_p = g_n cos(theta)`` (the along-bed pressure gradient
``-g cos(theta) dh/ds`` in normal depth ``h = H cos(theta)``). Friction ``f = tau_B/(rho h)``
acts against V and is applied by the integrator's projection (never reverses a node).

The loop does no I/O: ``simulate`` calls ``on_output(snapshot)`` at output times and
``progress(t, info)`` every ~0.5 s of wall time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from engine import fd_column, neighbours, sph
from engine.errors import NumericalInstability
from engine.integrators import TABLEAUX, project_friction
from engine.kernels import SUPPORT
from engine.rheology import basal_tau
from engine.terrain import sample_point


class Cancelled(Exception):
    """Raised by a progress callback to stop a run cleanly."""


@dataclass
class Physics:
    g: float
    rho: float  # density of the flowing column
    rho_b: float  # density carried by the grain contacts (rho - rho_w if saturated)
    rho_w: float
    law_id: int
    law_params: np.ndarray
    curvature: bool = True
    pore_model: str = "none"  # none | cosine | fd
    c_v: float = 0.0
    E_m: float = 0.0
    nz: int = 20
    fd_scheme: int = 2
    fd_theta: float = 0.5
    drained: np.ndarray | None = None  # permeable-zone raster (ny, nx) of 0/1 on the terrain grid
    # two-phase (phase 0 = solid, 1 = fluid); for one phase only row 0 is used
    law_ids: np.ndarray | None = None  # (2,) basal law id per phase
    params2: np.ndarray | None = None  # (2, K) basal law params per phase
    rho_f: np.ndarray | None = None  # (2,) density dividing the friction force, per phase
    rho_s: float = 2650.0
    n0: float = 0.4  # release porosity (pore volume of the skeleton)
    drag_law: int = -1
    drag_params: np.ndarray | None = None

    def laws(self):
        if self.law_ids is None:
            self.law_ids = np.array([self.law_id, self.law_id], np.int64)
            p = self.law_params
            self.params2 = np.ascontiguousarray(np.stack([p, p]))
            self.rho_f = np.array([self.rho, self.rho])
        return self.law_ids, self.params2, self.rho_f


@dataclass
class Numerics:
    dim: int
    kernel_id: int = 0
    integrator: str = "heun"
    cfl: float = 0.25
    alpha: float = 0.3
    shepard: bool = True
    smoothing: str = "constant"
    hsm_max_factor: float = 50.0
    stop_ke_fraction: float = 0.01
    max_steps: int = 2_000_000
    kernel_scale: float = 1.0  # 1 / (lattice sum of the kernel at the initial spacing)


@dataclass
class Particles:
    x: np.ndarray  # (N, 2)
    v: np.ndarray  # (N, 2)
    M: np.ndarray  # (N,) volume (m3; 1D: m2 per unit width)
    H: np.ndarray  # (N,) vertical depth (m)
    hsm: np.ndarray  # (N,) smoothing length (m)
    pb: np.ndarray  # (N,) basal excess pore pressure (Pa)
    active: np.ndarray  # (N,) bool: False once a node leaves the terrain
    p: np.ndarray | None = None  # (N, nz) FD pore-pressure columns
    phase: np.ndarray | None = None  # (N,) int8: 0 solid / mixture, 1 fluid (two-phase runs)
    hmix_prev: np.ndarray | None = None
    _terrain: object = None
    por_prev: np.ndarray | None = None
    Hsum: np.ndarray | None = None  # plain-summation depth of the last accepted evaluation
    Hsum_new: np.ndarray | None = None
    nbr_cap: int = 48  # capacity of the per-node neighbour list (grows when needed)
    _phase0: np.ndarray | None = None
    _zeros: np.ndarray | None = None
    _nbr: np.ndarray | None = None

    @property
    def n(self):
        return self.x.shape[0]

    def phase_or_zeros(self) -> np.ndarray:
        """The phase of every node (all 0, the mixture, in one-phase runs)."""
        if self.phase is not None:
            return self.phase
        if self._phase0 is None or self._phase0.shape[0] != self.n:
            self._phase0 = np.zeros(self.n, np.int8)
        return self._phase0

    def zeros(self) -> np.ndarray:
        if self._zeros is None or self._zeros.shape[0] != self.n:
            self._zeros = np.zeros(self.n)
        return self._zeros

    def neighbour_buffer(self) -> np.ndarray:
        """The (N, nbr_cap) neighbour-list buffer, reused between evaluations."""
        if self._nbr is None or self._nbr.shape != (self.n, self.nbr_cap):
            self._nbr = np.empty((self.n, self.nbr_cap), np.int32)
        return self._nbr


@dataclass
class RunResult:
    particles: Particles
    t: float
    n_steps: int
    n_rhs: int
    stopped_at_s: float | None
    wall_s: float
    volume_left_domain: float
    peak_ke: float
    history: list = field(default_factory=list)


# --------------------------------------------------------------------------- kernels
@njit(parallel=True, fastmath=True, cache=True)
def terrain_friction(derivs, x0, y0, dx, dy, x, v, H, pb, active, g, curvature,
                     law_ids, params, rho_f, phase, buoy_H, rho_w, drained_grid,
                     gp, fg, f, hn, cos_t, speed, grad, gn, drained):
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
            cos_t[i] = 1.0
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
        c = 1.0 / math.sqrt(1.0 + g2)
        vx = v[i, 0]
        vy = v[i, 1]
        q = 0.0
        if curvature:
            q = vx * vx * tmp[3] + 2.0 * vx * vy * tmp[4] + vy * vy * tmp[5]
        lam = (g + q) * c  # normal acceleration on the bed
        if lam < 0.0:
            lam = 0.0
        gn[i] = lam
        gp[i] = lam * c
        fg[i, 0] = -(g + q) * zx
        fg[i, 1] = -(g + q) * zy
        h = H[i] * c
        hn[i] = h
        cos_t[i] = c
        vz = vx * zx + vy * zy
        s = math.sqrt(vx * vx + vy * vy + vz * vz)
        speed[i] = s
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
        if h > 1e-9:
            ph = phase[i]
            pbe = pb[i] + rho_w * lam * buoy_H[i] * c
            tau = basal_tau(law_ids[ph], h, s, pbe, lam / g, params[ph])
            f[i] = tau / (rho_f[ph] * h)
        else:
            f[i] = 0.0


@njit(parallel=True, fastmath=True, cache=True)
def combine(acc_p, fg, grad, active, out):
    """a = (I - G G^T/(1+|G|^2)) (F_pressure + F_gravity)."""
    for i in prange(acc_p.shape[0]):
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
        out[i, 1] = gy - k * zy


@njit(parallel=True, cache=True)
def cosine_update(pb, hn, dH, cos_t, gp, c_v, rho_prime, rho_w, drained, dt, out):
    """Quarter-cosine pore pressure (eq. 4.63), integrated exactly over dt:
    d(dp_b)/dt = rho' g_p dH/dt - beta dp_b,  beta = pi^2 c_v / (4 h^2)."""
    for i in prange(pb.shape[0]):
        h = hn[i]
        if h <= 1e-9:
            out[i] = 0.0
            continue
        if drained[i]:
            # a permeable base drains the whole column in this model (MODEL.md section 5)
            out[i] = -rho_w * gp[i] / cos_t[i] * h if cos_t[i] > 0 else 0.0
            continue
        src = rho_prime * gp[i] * dH[i]
        beta = math.pi * math.pi * c_v / (4.0 * h * h)
        z = beta * dt
        if z < 1e-12:
            out[i] = pb[i] + src
        else:
            e = math.exp(-z)
            out[i] = pb[i] * e + src * (1.0 - e) / z


# --------------------------------------------------------------------------- evaluation
class _Eval:
    """Work arrays of one right-hand-side evaluation (allocated once per run)."""

    def __init__(self, n):
        self.gp = np.empty(n)
        self.fg = np.empty((n, 2))
        self.f = np.empty(n)
        self.hn = np.empty(n)
        self.cos = np.empty(n)
        self.speed = np.empty(n)
        self.grad = np.empty((n, 2))
        self.gn = np.empty(n)
        self.drained = np.zeros(n, np.bool_)
        self.accp = np.empty((n, 2))
        self.dHdt = np.empty(n)
        self.vrel = np.empty(n)
        self.hmix = None  # two-phase only: mixture depth, porosity (evaluate2)
        self.por = None


def evaluate(P: Particles, x, v, H_prev, terrain, walls, phys: Physics, num: Numerics, pb):
    """One right-hand side at (x, v): returns (a, f, dHdt, H, eval-arrays)."""
    if P.phase is not None:
        from engine.twophase_solver import evaluate2

        return evaluate2(P, x, v, H_prev, terrain, walls, phys, num, pb)
    n = x.shape[0]
    sup = SUPPORT[num.kernel_id]
    hsm = P.hsm
    active = P.active
    if walls.shape[0]:
        src, gx, gv = sph.wall_ghosts(x, v, P.M, H_prev, hsm, active, n, walls, sup)
    else:
        src = np.zeros(0, np.int64)
    if src.shape[0]:
        X = np.concatenate((x, gx))
        V = np.concatenate((v, gv))
        M = np.concatenate((P.M, P.M[src]))
        HS = np.concatenate((hsm, hsm[src]))
        act = np.concatenate((active, np.ones(src.shape[0], np.bool_)))
    else:
        X, V, M, HS, act = x, v, P.M, hsm, active
    amax = float(hsm[active].max()) if active.any() else float(hsm.max())
    cl = neighbours.build(X, sup * amax, act)
    cells = cl.unpack()
    # Shepard normalization (eq. 4.80) with the partition-of-unity weights M_j / H_j of the
    # previous evaluation's plain summation (one pass instead of two).
    Hsum_prev = P.Hsum if P.Hsum is not None else H_prev
    inv = np.where(Hsum_prev > 0, P.M / np.maximum(Hsum_prev, 1e-300), 0.0)
    inv_all = np.concatenate((inv, inv[src])) if src.shape[0] else inv
    Hall = np.empty(X.shape[0])
    Hsum = np.empty(n)
    nnb = np.empty(n, np.int32)
    while True:
        nbr = P.neighbour_buffer()
        sph.depth(X, M, inv_all, HS, act, n, num.kernel_id, num.dim, num.shepard, num.kernel_scale,
                  *cells, Hall[:n], Hsum, nbr, nnb)
        mx = int(nnb.max()) if n else 0
        if mx <= P.nbr_cap:
            break
        P.nbr_cap = mx + 8  # more neighbours than the list holds: enlarge and redo
    if src.shape[0]:
        Hall[n:] = Hall[src]
    P.Hsum_new = Hsum
    H = Hall[:n]
    e = _Eval(n)
    d = terrain.derivs
    drained_grid = phys.drained if phys.drained is not None else np.zeros((1, 1), np.int8)
    law_ids, params2, rho_f = phys.laws()
    terrain_friction(d, terrain.x0, terrain.y0, terrain.dx, terrain.dy, x, v, H, pb, active,
                     phys.g, phys.curvature, law_ids, params2, rho_f, P.phase_or_zeros(), P.zeros(),
                     phys.rho_w, drained_grid,
                     e.gp, e.fg, e.f, e.hn, e.cos, e.speed, e.grad, e.gn, e.drained)
    gp_all = np.concatenate((e.gp, e.gp[src])) if src.shape[0] else e.gp
    cw = np.sqrt(np.maximum(gp_all, 0.0) * np.maximum(Hall, 0.0))
    sph.pressure_forces(X, V, M, Hall, HS, gp_all, cw, act, n, num.kernel_id, num.dim, num.alpha,
                        nbr, nnb, e.accp, e.dHdt, e.vrel)
    a = np.empty((n, 2))
    combine(e.accp, e.fg, e.grad, active, a)
    if num.dim == 1:
        a[:, 1] = 0.0
    return a, e.f, e.dHdt, H, e


def time_step(P: Particles, e: _Eval, a, num: Numerics) -> float:
    act = P.active
    if not act.any():
        return math.inf
    hsm = P.hsm[act]
    Hw = e.hmix if e.hmix is not None else P.H  # wave speed of the mixture depth
    c = np.sqrt(np.maximum(e.gp[act], 0.0) * np.maximum(Hw[act], 0.0))
    s = e.speed[act]
    dt1 = np.min(hsm / (s + c + 1e-12))
    vr = e.vrel[act]
    dt2 = 0.5 * np.min(hsm / (vr + 1e-12))
    am = np.sqrt(a[act, 0] ** 2 + a[act, 1] ** 2)
    dt3 = np.min(np.sqrt(hsm / (am + 1e-12)))
    return num.cfl * min(dt1, dt2, dt3)


# --------------------------------------------------------------------------- loop
def simulate(P: Particles, terrain, walls: np.ndarray, phys: Physics, num: Numerics,
             end_time: float, output_interval: float, on_output=None, progress=None,
             erosion=None) -> RunResult:
    """Integrate from t = 0 to ``end_time`` (or until the stop criterion)."""
    A, b = TABLEAUX[num.integrator]
    ns = len(b)
    walls = np.ascontiguousarray(walls, dtype=np.float64).reshape(-1, 4)
    t = 0.0
    n_steps = 0
    n_rhs = 0
    peak_ke = 0.0
    stopped_at = None
    wall0 = time.perf_counter()
    last_prog = wall0
    next_out = 0.0
    hsm0 = P.hsm.copy()
    kmon = hsm0 / np.maximum(P.M / np.maximum(P.H, 1e-12), 1e-300) ** (1.0 / num.dim)
    vol_out = 0.0
    rho_prime = phys.rho_b
    nz = phys.nz
    if phys.pore_model == "fd" and P.p is None:
        P.p = np.zeros((P.n, nz))
        fd_column.init_profile(P.pb, nz, P.p)
    history = []
    while True:
        # stage 1 at the current state
        a1, f1, dh1, H1, e1 = evaluate(P, P.x, P.v, P.H, terrain, walls, phys, num, P.pb)
        n_rhs += 1
        P.H = H1
        P.Hsum = P.Hsum_new
        if not np.all(np.isfinite(a1[P.active])) or not np.all(np.isfinite(H1[P.active])):
            raise NumericalInstability(f"non-finite state at t = {t:.4g} s (step {n_steps})")
        ke = 0.5 * phys.rho * float(np.sum(P.M[P.active] * e1.speed[P.active] ** 2))
        peak_ke = max(peak_ke, ke)
        # outputs
        if t >= next_out - 1e-9 * max(1.0, end_time):
            snap = _snapshot(P, e1, t, ke)
            history.append({"t": t, "ke": ke})
            if on_output is not None:
                on_output(snap)
            next_out += output_interval
        # stop?
        if t >= end_time - 1e-12 * max(1.0, end_time):
            break
        moving = P.active & (e1.speed > 0.1)
        vol_act = float(P.M[P.active].sum())
        frac_moving = float(P.M[moving].sum()) / vol_act if vol_act > 0 else 0.0
        if num.stop_ke_fraction > 0 and peak_ke > 0 and ke < num.stop_ke_fraction * peak_ke \
                and frac_moving < 0.01 and t > 2 * output_interval:
            stopped_at = t
            if on_output is not None and history[-1]["t"] != t:
                on_output(_snapshot(P, e1, t, ke))
            break
        if num.stop_ke_fraction > 0 and peak_ke == 0.0 and t > min(end_time, 1.0):
            stopped_at = t  # nothing moves: the mass is held at rest
            if on_output is not None and history[-1]["t"] != t:
                on_output(_snapshot(P, e1, t, ke))
            break
        if n_steps >= num.max_steps:
            break
        dt = time_step(P, e1, a1, num)
        dt = min(dt, next_out - t, end_time - t, output_interval)
        if not dt > 0:
            dt = max(next_out - t, 1e-9)
        # Runge-Kutta stages with friction projection
        x0, v0 = P.x, P.v
        As = [a1]
        Fs = [f1]
        Vs = [v0]
        Ds = [dh1]
        Hprev = H1
        for k in range(1, ns):
            xk = x0.copy()
            wk = v0.copy()
            Fk = np.zeros(P.n)
            for j in range(k):
                if A[k, j] != 0.0:
                    xk += dt * A[k, j] * Vs[j]
                    wk += dt * A[k, j] * As[j]
                    Fk += dt * A[k, j] * Fs[j]
            vk = np.empty_like(wk)
            grad = terrain.sample(xk)[:, 1:3]
            project_friction(wk, Fk, grad, P.active, vk)
            ak, fk, dhk, Hk, _ = evaluate(P, xk, vk, Hprev, terrain, walls, phys, num, P.pb)
            n_rhs += 1
            Hprev = Hk
            As.append(ak)
            Fs.append(fk)
            Vs.append(vk)
            Ds.append(dhk)
        xn = x0.copy()
        wn = v0.copy()
        Fn = np.zeros(P.n)
        dH = np.zeros(P.n)
        for j in range(ns):
            xn += dt * b[j] * Vs[j]
            wn += dt * b[j] * As[j]
            Fn += dt * b[j] * Fs[j]
            dH += dt * b[j] * Ds[j]
        vn = np.empty_like(wn)
        grad = terrain.sample(xn)[:, 1:3]
        project_friction(wn, Fn, grad, P.active, vn)
        if num.dim == 1:
            xn[:, 1] = 0.0
            vn[:, 1] = 0.0
        if walls.shape[0]:
            sph.enforce_walls(x0, xn, vn, P.active, walls)
        two = P.phase is not None
        if two:
            from engine.twophase_solver import drag_step

            P.x, P.v = xn, vn
            drag_step(P, e1, phys, num, dt)
            xn, vn = P.x, P.v
        # pore pressure
        if two and phys.pore_model != "none":
            # mixture depth change at the solid nodes over the step (lagged by one step)
            hmix = e1.hmix * e1.cos
            if P.hmix_prev is not None:
                dHm = (e1.hmix - P.hmix_prev)
            else:
                dHm = np.zeros(P.n)
            P.hmix_prev = e1.hmix.copy()
            if phys.pore_model == "fd":
                por_prev = P.por_prev if P.por_prev is not None else e1.por
                P.por_prev = e1.por.copy()
                h_old = np.maximum(hmix - dHm * e1.cos, 0.0)
                pn = np.empty_like(P.p)
                fd_column.fd_step(P.p, h_old, hmix, np.clip(por_prev, 0, 0.999), np.clip(e1.por, 0, 0.999),
                                  np.full(P.n, phys.c_v), np.full(P.n, phys.E_m), rho_prime * e1.gn,
                                  phys.rho_w * e1.gn, e1.drained, dt, phys.fd_scheme, phys.fd_theta, pn)
                pn[P.phase != 0] = 0.0
                P.p = pn
                P.pb = pn[:, 0].copy()
            else:
                pbn = np.empty(P.n)
                cosine_update(P.pb, hmix, dHm, e1.cos, e1.gp, phys.c_v, rho_prime, phys.rho_w,
                              e1.drained, dt, pbn)
                P.pb = np.where(P.phase == 0, pbn, 0.0)
        elif phys.pore_model == "cosine":
            pbn = np.empty(P.n)
            cosine_update(P.pb, e1.hn, dH, e1.cos, e1.gp, phys.c_v, rho_prime, phys.rho_w,
                          e1.drained, dt, pbn)
            P.pb = pbn
        elif phys.pore_model == "fd":
            h_old = e1.hn
            h_new = np.maximum(e1.hn + dH * e1.cos, 0.0)
            nn = np.zeros(P.n)
            cv = np.full(P.n, phys.c_v)
            Em = np.full(P.n, phys.E_m)
            rpg = rho_prime * e1.gn
            rwg = phys.rho_w * e1.gn
            pn = np.empty_like(P.p)
            fd_column.fd_step(P.p, h_old, h_new, nn, nn, cv, Em, rpg, rwg, e1.drained, dt,
                              phys.fd_scheme, phys.fd_theta, pn)
            P.p = pn
            P.pb = pn[:, 0].copy()
        # smoothing length
        if num.smoothing == "monaghan":
            Hs = np.maximum(P.H + dH, 1e-12)
            P.hsm = np.clip(kmon * (P.M / Hs) ** (1.0 / num.dim), 0.5 * hsm0,
                            num.hsm_max_factor * hsm0)
        elif num.smoothing == "benz":
            ratio = np.maximum(1.0 + dH / np.maximum(P.H, 1e-12), 1e-3)
            P.hsm = np.clip(P.hsm * ratio ** (-1.0 / num.dim), 0.5 * hsm0, num.hsm_max_factor * hsm0)
        P.x, P.v = xn, vn
        # leaving the terrain
        inside = terrain.inside(P.x)
        gone = P.active & ~inside
        if gone.any():
            vol_out += float(P.M[gone].sum())
            P.active = P.active & inside
            P.v[gone] = 0.0
        if erosion is not None:
            erosion(P, e1, dt)
        t += dt
        n_steps += 1
        now = time.perf_counter()
        if progress is not None and now - last_prog > 0.5:
            last_prog = now
            progress(t, {"steps": n_steps, "particles": int(P.active.sum()),
                         "steps_per_s": n_steps / max(now - wall0, 1e-9)})
    return RunResult(P, t, n_steps, n_rhs, stopped_at, time.perf_counter() - wall0, vol_out,
                     peak_ke, history)


def _snapshot(P: Particles, e: _Eval, t: float, ke: float) -> dict:
    act = P.active
    hn = np.where(act, e.hn, 0.0)
    rho_scale = np.where((hn > 0) & (e.gn > 0), e.gn * hn, 1.0)
    return {
        "t": t,
        "x": P.x.copy(),
        "v": P.v.copy(),
        "speed": np.where(act, e.speed, 0.0),
        "h": hn,  # normal depth
        "H": P.H.copy(),
        "M": P.M.copy(),
        "hsm": P.hsm.copy(),
        "pb": np.where(act, P.pb, 0.0),
        "pb_over_gh": P.pb / rho_scale,
        "active": act.copy(),
        "cos": e.cos.copy(),
        "ke": ke,
        "p_column": None if P.p is None else P.p.copy(),
        "phase": None if P.phase is None else P.phase,
    }
