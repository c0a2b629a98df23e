"""Right-hand side and interaction step of the two-phase model (see engine/twophase.py)."""

from __future__ import annotations

import numpy as np

from engine import neighbours, sph, twophase
from engine.kernels import SUPPORT


def _ghosted(P, x, v, H_prev, walls, sup):
    n = x.shape[0]
    if walls.shape[0]:
        src, gx, gv = sph.wall_ghosts(x, v, P.M, H_prev, P.hsm, P.active, n, walls, sup)
    else:
        src = np.zeros(0, np.int64)
        gx = gv = np.zeros((0, 2))
    return src, gx, gv


def evaluate2(P, x, v, H_prev, terrain, walls, phys, num, pb):
    from engine.solver import _Eval, combine, terrain_friction

    n = x.shape[0]
    sup = SUPPORT[num.kernel_id]
    src, gx, gv = _ghosted(P, x, v, H_prev, walls, sup)
    ng = src.shape[0]
    cat = (lambda a, b: np.concatenate((a, b))) if ng else (lambda a, b: a)
    X = cat(x, gx)
    V = cat(v, gv)
    M = cat(P.M, P.M[src])
    HS = cat(P.hsm, P.hsm[src])
    PH = cat(P.phase, P.phase[src])
    act = cat(P.active, np.ones(ng, np.bool_))
    PB = cat(pb, pb[src])
    Hsum_prev = P.Hsum if P.Hsum is not None else H_prev
    inv = np.where(Hsum_prev > 0, P.M / np.maximum(Hsum_prev, 1e-300), 0.0)
    INV = cat(inv, inv[src])
    amax = float(P.hsm[P.active].max()) if P.active.any() else float(P.hsm.max())
    cl = neighbours.build(X, sup * amax, act)
    cells = cl.unpack()
    H_own = np.empty(n)
    Hsum = np.empty(n)
    H_oth = np.empty(n)
    v_oth = np.empty((n, 2))
    pb_oth = np.empty(n)
    nnb = np.empty(n, np.int32)
    while True:
        nbr = P.neighbour_buffer()
        twophase.depth2(X, V, M, INV, HS, PH, PB, act, n, num.kernel_id, num.dim, num.shepard,
                        num.kernel_scale, *cells, H_own, Hsum, H_oth, v_oth, pb_oth, nbr, nnb)
        if (int(nnb.max()) if n else 0) <= P.nbr_cap:
            break
        P.nbr_cap = int(nnb.max()) + 8
    P.Hsum_new = Hsum
    solid = P.phase == 0
    hmix = H_own + H_oth
    with np.errstate(invalid="ignore", divide="ignore"):
        H_w = np.where(solid, H_oth, H_own)
        por = np.where(hmix > 0, H_w / np.maximum(hmix, 1e-300), 0.0)
    dp = np.where(solid, pb, pb_oth)
    # buoyancy of the grains (Archimedes): the water displaced by the submerged solid volume,
    # so the contacts carry (rho_s - rho_w) g h_s as in a saturated one-phase mixture
    buoy = np.where(solid, np.minimum(H_oth, H_own), 0.0)
    e = _Eval(n)
    law_ids, params2, rho_f = phys.laws()
    drained_grid = phys.drained if phys.drained is not None else np.zeros((1, 1), np.int8)
    d = terrain.derivs
    terrain_friction(d, terrain.x0, terrain.y0, terrain.dx, terrain.dy, x, v, H_own, dp * solid, P.active,
                     phys.g, phys.curvature, law_ids, params2, rho_f, P.phase, buoy, phys.rho_w, drained_grid,
                     e.gp, e.fg, e.f, e.hn, e.cos, e.speed, e.grad, e.gn, e.drained)
    rho_a = np.where(solid, phys.rho_s, phys.rho_w)
    Hsafe = np.maximum(H_own, 1e-12)
    sign = np.where(solid, -1.0, 1.0)
    Pd = 0.5 * e.gp * hmix / Hsafe + sign * dp * hmix * por / (rho_a * Hsafe * Hsafe)
    Pd = np.where(H_own > 0, Pd, 0.0)
    na = np.where(solid, 1.0 - por, por)
    cw = np.sqrt(np.maximum(e.gp * hmix, 0.0))
    Hall = cat(H_own, H_own[src])
    accp = np.empty((n, 2))
    gradn = np.empty((n, 2))
    twophase.forces2(X, V, M, Hall, HS, cat(Pd, Pd[src]), cat(na, na[src]), PH, act, n, num.kernel_id,
                     num.dim, num.alpha, cat(cw, cw[src]), nbr, nnb, accp, e.dHdt, e.vrel, gradn)
    coef = (0.5 * phys.rho_w * e.gp * hmix ** 2 + dp * hmix) / (rho_a * Hsafe)
    coef = np.where(H_own > 0, coef, 0.0)
    accp += coef[:, None] * gradn
    a = np.empty((n, 2))
    combine(accp, e.fg, e.grad, P.active, a)
    if num.dim == 1:
        a[:, 1] = 0.0
    e.accp = accp
    e.hmix = hmix
    e.por = por
    e.H_oth = H_oth
    e.v_oth = v_oth
    e.dp = dp
    return a, e.f, e.dHdt, H_own, e


def drag_step(P, e, phys, num, dt):
    """Apply the interaction drag exactly over dt (pairwise, conservative); returns the
    total momentum exchanged (should be ~0) for diagnostics."""
    if phys.drag_law < 0:
        return 0.0
    n = P.n
    sup = SUPPORT[num.kernel_id]
    A = np.where(P.H > 0, P.M / np.maximum(P.H, 1e-300), 0.0)
    rho_a = np.where(P.phase == 0, phys.rho_s, phys.rho_w)
    mass = rho_a * P.M
    amax = float(P.hsm[P.active].max()) if P.active.any() else float(P.hsm.max())
    cl = neighbours.build(P.x, sup * amax, P.active)
    Kt = np.empty(n)
    sc = num.kernel_scale
    cnt = np.empty(n, np.int32)
    while True:
        nbr = P.neighbour_buffer()  # free between evaluations: reused for the drag partners
        kv = np.empty(nbr.shape)
        twophase.drag_totals(P.x, A, e.hmix, e.por, P.hsm, P.phase, P.active, n, num.kernel_id, num.dim,
                             phys.drag_law, phys.drag_params, sc, *cl.unpack(), Kt, nbr, kv, cnt)
        mx = int(cnt.max()) if n else 0
        if mx <= P.nbr_cap:
            break
        P.nbr_cap = mx + 8
    Ft = np.empty(n)
    twophase.drag_fractions(mass, P.active, n, Kt, dt, nbr, kv, cnt, Ft)
    Fm = np.empty(n)
    twophase.drag_fmax(P.active, n, Kt, Ft, nbr, cnt, Fm)
    dv = np.empty((n, 2))
    imp = np.empty((n, 2))
    twophase.drag_exchange(P.v, mass, P.active, n, Kt, Ft, Fm, dt, nbr, kv, cnt, dv, imp)
    P.v = P.v + dv
    if num.dim == 1:
        P.v[:, 1] = 0.0
    return float(np.abs(imp.sum(axis=0)).max())
