"""Two phases: solid and fluid SPH node sets (thesis 3.4-3.5, 4.5; docs/model.md section 3).

Both node sets live in one particle array with ``phase`` 0 (solid) or 1 (fluid). At a node
of one phase the other phase's depth, velocity and (for fluid nodes) basal excess pore
pressure are interpolated from the other phase's nodes (soil-soil and soil-water
interactions, Figure 4-3); then ``h = h_s + h_w`` and ``n = h_w / h``.

Pressure per unit density of phase a (docs/model.md section 3, pressure convention ``g > 0``)::

    P_s = 1/2 g_p h h_s - dp_w h n / rho_s        P_w = 1/2 g_p h h_w + dp_w h n / rho_w

in the symmetric SPH form over the node's own phase, plus the interface term
``(1/2 rho_w g_p h^2 + dp_w h) grad(n_a) / (rho_a h_a)`` with ``n_w = n``, ``n_s = 1 - n``;
``dp_w`` is the depth-averaged excess pore pressure (``pbar``, ``pbar_mix`` in the code; the
overbar of eq. 3.164-3.169: the integral of the pore pressure over the depth is ``1/2 rho_w g h^2 + dp_w h``), the mean of the
SPH-FD column or 2/pi of the quarter cosine's basal value; the basal laws take the basal
excess (eq. 2.99). Over a drained rack the basal excess is ``-rho_w g h`` while the column
above keeps its own: the basal value in the pressures would make the fluid's negative.

The interaction force ``R = C (v_w - v_s)`` per unit volume is applied after each step
pairwise between a solid node i and a fluid node j with the coupling
``K_ij = C(n_ij) h_ij A_i A_j W_ij`` (A = node plan area), exactly integrated over dt with
the shared-inertia exponential (``K_ij`` carries the kernel's lattice normalization)::

    J_ij = K_ij [w0_ij phi + (w_ij - w0_ij) psi],  phi = (1 - exp(-x)) / lambda_ij,  psi = (dt - phi) / x,
    x = lambda_ij dt,  lambda_ij = K_i / m_i + K_j / m_j,  K_i = sum_j K_ij

with ``w_ij = v_j - v_i - Gbar_ij (x_j - x_i)`` the pair's local relative velocity (the flow's
own velocity gradient over the pair's distance taken out) after the step's other forces and
``w0_ij`` the same at the step's start (``drag_exchange``: those forces as a constant forcing
under the drag, integrated exactly)

``J_ij`` acts on i and ``-J_ij`` on j, so momentum is exchanged equal and opposite to
round-off; where a node's partners differ (edges, fronts) the pair's impulse is scaled by
``1 / max(1, Fmax_i, Fmax_j)`` (``F_i = sum_j K_ij phi_ij / m_i``, ``Fmax_i`` the largest
``F_i + F_j`` over i's partners), so no pair overshoots (stable for any stiffness);
and for uniform fields the relative velocity relaxes exactly as ``exp(-t/tau)``,
``1/tau = C (1/((1-n) rho_s) + 1/(n rho_w))``.
"""

from __future__ import annotations

import math

from numba import njit, prange

from engine.interaction import drag_coeff, relax_rate
from engine.kernels import W, W_dW, support


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def depth2(x, v, vol, inv, hsm, phase, pbar, active, nreal, kernel_id, dim, shepard, scale, off, nbr,
           H, Hsum, H_oth, v_oth, pbar_oth, cnt, pj, pdx, pdy, pdw):
    """Own-phase (Shepard) depth, the other phase's depth, velocity and basal excess pore
    pressure at every node, over node i and its Verlet list; the own-phase pairs inside the
    support are kept for ``forces2`` at ``off[i] : off[i] + cnt[i]`` (as ``sph.depth``)."""
    sup = support(kernel_id)
    for i in prange(nreal):
        H[i] = 0.0
        Hsum[i] = 0.0
        H_oth[i] = 0.0
        v_oth[i, 0] = 0.0
        v_oth[i, 1] = 0.0
        pbar_oth[i] = 0.0
        cnt[i] = 0
        if not active[i]:
            continue
        x_i = x[i, 0]
        y_i = x[i, 1]
        hsm_i = hsm[i]
        ph = phase[i]
        w0 = W(kernel_id, 0.0, hsm_i, dim)
        num = vol[i] * w0
        den = inv[i] * w0
        on = 0.0
        ovx = 0.0
        ovy = 0.0
        opbar = 0.0
        c = off[i]
        for k in range(off[i], off[i + 1]):
            j = nbr[k]
            if not active[j]:
                continue
            dx = x_i - x[j, 0]
            dy = y_i - x[j, 1]
            r2 = dx * dx + dy * dy
            hsm_ij = 0.5 * (hsm_i + hsm[j])
            rs = sup * hsm_ij
            if r2 >= rs * rs:
                continue
            r = math.sqrt(r2)
            w, dw = W_dW(kernel_id, r, hsm_ij, dim)
            mw = vol[j] * w
            if phase[j] == ph:
                num += mw
                den += inv[j] * w
                pj[c] = j
                pdx[c] = dx
                pdy[c] = dy
                pdw[c] = dw / r if r > 0.0 else 0.0
                c += 1
            else:
                on += mw
                ovx += mw * v[j, 0]
                ovy += mw * v[j, 1]
                opbar += mw * pbar[j]
        cnt[i] = c - off[i]
        Hsum[i] = num * scale
        H[i] = num / den if (shepard and den > 0.0) else num * scale
        H_oth[i] = on * scale
        if on > 0.0:
            v_oth[i, 0] = ovx / on
            v_oth[i, 1] = ovy / on
            pbar_oth[i] = opbar / on


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def forces2(v, vol, H, hsm, Pd, na, active, nreal, alpha, cw, off, cnt, pj, pdx, pdy, pdw,
            acc, dHdt, vrel, gradn):
    """Own-phase symmetric pressure force with P/H^2 = Pd, viscosity, continuity, grad(n_a),
    over the own-phase pairs kept by depth2."""
    for i in prange(nreal):
        acc[i, 0] = 0.0
        acc[i, 1] = 0.0
        dHdt[i] = 0.0
        vrel[i] = 0.0
        gradn[i, 0] = 0.0
        gradn[i, 1] = 0.0
        if not active[i] or H[i] <= 0.0:
            continue
        ax = 0.0
        ay = 0.0
        dh = 0.0
        vr = 0.0
        gnx = 0.0
        gny = 0.0
        for k in range(off[i], off[i] + cnt[i]):
            j = pj[k]
            if H[j] <= 0.0:
                continue
            dx = pdx[k]
            dy = pdy[k]
            r2 = dx * dx + dy * dy
            if r2 == 0.0:
                continue
            hsm_ij = 0.5 * (hsm[i] + hsm[j])
            dw = pdw[k]
            gx = dw * dx
            gy = dw * dy
            dvx = v[i, 0] - v[j, 0]
            dvy = v[i, 1] - v[j, 1]
            term = Pd[i] + Pd[j]
            vdotr = dvx * dx + dvy * dy
            if vdotr < 0.0 and alpha > 0.0:
                mu_ij = hsm_ij * vdotr / (r2 + 0.01 * hsm_ij * hsm_ij)
                term += -alpha * 0.5 * (cw[i] + cw[j]) * mu_ij / (0.5 * (H[i] + H[j]))
            ax -= vol[j] * term * gx
            ay -= vol[j] * term * gy
            dh += vol[j] * (dvx * gx + dvy * gy)
            area_j = vol[j] / H[j]
            gnx += area_j * (na[j] - na[i]) * gx
            gny += area_j * (na[j] - na[i]) * gy
            s2 = dvx * dvx + dvy * dvy
            if s2 > vr:
                vr = s2
        acc[i, 0] = ax
        acc[i, 1] = ay
        dHdt[i] = dh
        vrel[i] = math.sqrt(vr)
        gradn[i, 0] = gnx
        gradn[i, 1] = gny


@njit(cache=True, nogil=True, fastmath=True)
def fields2(H, H_oth, pbar, pbar_oth, phase, nreal, por0, H_mix, por, pbar_mix, buoy, na):
    """Per node of the two-phase model: mixture depth ``H_mix`` = h_s + h_w, porosity
    ``por`` n = h_w / h, the depth-averaged excess pore pressure of the phase pressures seen by
    the node ``pbar_mix`` (``pbar``: the solid nodes' own, eq. 3.164-3.169; ``pbar_oth`` its
    interpolation at the fluid nodes), the Archimedes buoyancy depth ``buoy`` of a solid node
    and the node's volume fraction ``na`` n_a (n_w = n, n_s = 1 - n).

    Buoyancy: the skeleton of a solid depth h_s packed at the release porosity n0 holds the
    pore volume n0 / (1 - n0) h_s; the fluid depth h_w fills it from the base, so the solid
    submerged is ``min(h_s, h_w (1 - n0) / n0)``: all of it in a saturated mixture
    (h_w >= n0 / (1 - n0) h_s, at any n0), less where the fluid has run off. The grain
    contacts of a saturated solid then carry (rho_s - rho_w) g h_s = (rho - rho_w) g h, the
    effective weight of the thesis's frictional law (eq. 2.99, 2.101)."""
    f = (1.0 - por0) / por0 if por0 > 0.0 else 0.0
    for i in range(nreal):
        s = phase[i] == 0
        H_mix_i = H[i] + H_oth[i]
        H_mix[i] = H_mix_i
        H_w = H_oth[i] if s else H[i]
        por_i = H_w / H_mix_i if H_mix_i > 0.0 else 0.0
        por[i] = por_i
        pbar_mix[i] = pbar[i] if s else pbar_oth[i]
        buoy[i] = min(H_oth[i] * f, H[i]) if s else 0.0
        na[i] = 1.0 - por_i if s else por_i


@njit(cache=True, nogil=True, fastmath=True)
def pressure2(H, H_mix, por, pbar_mix, phase, gp, rho_s, rho_w, nreal, Pd, cw, coef):
    """P/H^2 of the own phase (thesis 3.4-3.5): ``1/2 g_p h / H_a -+ dp h n / (rho_a H_a^2)``,
    the wave speed sqrt(g_p h), and the coefficient of grad(n_a) in the interface term."""
    for i in range(nreal):
        s = phase[i] == 0
        rho_a = rho_s if s else rho_w
        H_i = H[i]
        H_pos = H_i if H_i > 1e-12 else 1e-12
        sign = -1.0 if s else 1.0
        H_mix_i = H_mix[i]
        if H_i > 0.0:
            Pd[i] = 0.5 * gp[i] * H_mix_i / H_pos + sign * pbar_mix[i] * H_mix_i * por[i] / (rho_a * H_pos * H_pos)
            coef[i] = (0.5 * rho_w * gp[i] * H_mix_i * H_mix_i + pbar_mix[i] * H_mix_i) / (rho_a * H_pos)
        else:
            Pd[i] = 0.0
            coef[i] = 0.0
        c2 = gp[i] * H_mix_i
        cw[i] = math.sqrt(c2) if c2 > 0.0 else 0.0


@njit(cache=True, inline="always")
def _clip_por(n):
    """A porosity inside the drag laws' open interval (0, 1): clipped to [1e-6, 1 - 1e-6]."""
    if n < 1e-6:
        return 1e-6
    if n > 1.0 - 1e-6:
        return 1.0 - 1e-6
    return n


@njit(cache=True, inline="always")
def _kij(i, j, x, area, H_mix, por, hsm, kernel_id, dim, sup, law_id, dparams, scale):
    dx = x[i, 0] - x[j, 0]
    dy = x[i, 1] - x[j, 1]
    r2 = dx * dx + dy * dy
    hsm_ij = 0.5 * (hsm[i] + hsm[j])
    if r2 >= (sup * hsm_ij) ** 2:
        return 0.0
    C = drag_coeff(law_id, _clip_por(0.5 * (por[i] + por[j])), dparams)
    return C * 0.5 * (H_mix[i] + H_mix[j]) * area[i] * area[j] * W(kernel_id, math.sqrt(r2), hsm_ij, dim) * scale


@njit(parallel=True, nogil=True, fastmath=False, cache=True)
def drag_totals(x, area, H_mix, por, hsm, phase, active, nreal, kernel_id, dim, law_id, dparams, scale,
                off, nbr, k_tot, pj, k_pair, cnt):
    """K_i = sum_j K_ij over the other phase's nodes j of node i's Verlet list (ghosts
    excluded); the partners and their K_ij are kept in pj, k_pair at off[i] : off[i] + cnt[i]."""
    sup = support(kernel_id)
    for i in prange(nreal):
        k_tot[i] = 0.0
        cnt[i] = 0
        if not active[i]:
            continue
        s = 0.0
        c = off[i]
        for k in range(off[i], off[i + 1]):
            j = nbr[k]
            if j >= nreal or phase[j] == phase[i] or not active[j]:
                continue
            k_ij = _kij(i, j, x, area, H_mix, por, hsm, kernel_id, dim, sup, law_id, dparams, scale)
            if k_ij <= 0.0:
                continue
            s += k_ij
            pj[c] = j
            k_pair[c] = k_ij
            c += 1
        k_tot[i] = s
        cnt[i] = c - off[i]


@njit(parallel=True, nogil=True, fastmath=False, cache=True)
def drag_fractions(mass, active, nreal, k_tot, dt, off, pj, k_pair, cnt, F_tot):
    """F_i = sum_j K_ij phi_ij / m_i: the fraction of the way node i moves toward its partners."""
    for i in prange(nreal):
        F_tot[i] = 0.0
        if not active[i] or k_tot[i] <= 0.0:
            continue
        li = k_tot[i] / mass[i]
        s = 0.0
        for k in range(off[i], off[i] + cnt[i]):
            j = pj[k]
            if k_tot[j] <= 0.0:
                continue
            lam_ij = li + k_tot[j] / mass[j]
            z = lam_ij * dt
            phi = (1.0 - math.exp(-z)) / lam_ij if z > 1e-12 else dt
            s += k_pair[k] * phi
        F_tot[i] = s / mass[i]


@njit(parallel=True, nogil=True, fastmath=False, cache=True)
def drag_fmax(active, nreal, k_tot, F_tot, off, pj, cnt, F_max):
    """Fmax_i = max over partners j of F_i + F_j (the pair limiter of drag_exchange)."""
    for i in prange(nreal):
        F_max[i] = 0.0
        if not active[i] or k_tot[i] <= 0.0:
            continue
        m = 0.0
        for k in range(off[i], off[i] + cnt[i]):
            j = pj[k]
            if k_tot[j] <= 0.0:
                continue
            f = F_tot[i] + F_tot[j]
            if f > m:
                m = f
        F_max[i] = m


# velocity_gradient's 2D guard: G = 0 where det(M) <= LSQ_DET_MIN (tr(M) / 2)^2 (neighbours nearly on a line)
LSQ_DET_MIN = 0.25
# velocity_gradient's 2D edge guard: G = 0 where the own-phase neighbours' kernel-weighted centroid
# lies more than LSQ_EDGE_MAX h from the node (one-sided: a front, a lateral edge)
LSQ_EDGE_MAX = 0.2


@njit(parallel=True, nogil=True, fastmath=False, cache=True)
def velocity_gradient(x, v, hsm, phase, active, nreal, kernel_id, dim, off, nbr, G, edge=0.0, carrier=-1):
    """G[i] = the own-phase velocity gradient at node i, ``G[i, a, b] = d v_a / d x_b``, by the
    kernel-weighted least squares ``G = B M^-1`` with ``M = sum_j w_ij d_ij d_ij^T``,
    ``B = sum_j w_ij (v_j - v_i) d_ij^T``, ``d_ij = x_j - x_i``, ``w_ij = -W'(r)/r`` over the
    own phase's real neighbours within the support: exact for a linear velocity field,
    also one-sided at a front or a wall (ghosts excluded); 0 with fewer neighbours than the
    dimension needs. 1D: only ``G[i, 0, 0]``.

    ``carrier = p >= 0`` (``substeps.Drag`` passes 0, the solid, in 2D): the gradient of phase
    p's field at every node instead, over its phase-p neighbours only ("own-phase" below then
    reads "phase-p"). At a node of phase p that is the fit above; at a node of the other phase
    (whose own velocity is not in phase p's field) the affine fit ``v_j - v_i = a + G d_ij``,
    the intercept ``a`` eliminated (``M - m m^T / m0``, ``B - b m^T / m0`` with ``m0 = sum
    w_ij``, ``m = sum w_ij d_ij``, ``b = sum w_ij (v_j - v_i)``): exact for a linear phase-p
    field. The other phase's velocity, hence the phases' slip, never enters the gradient, and
    the drag's offset carries the solid's field from node to node.

    2D guard: ``G[i] = 0`` where ``det(M) <= LSQ_DET_MIN (tr(M) / 2)^2`` (``LSQ_DET_MIN`` =
    0.25: M's eigenvalue ratio ``lambda_min / lambda_max <= 7 - sqrt(48) = 0.072``, the
    neighbours' spread across their main direction under 0.27 of that along it), i.e. where
    node i's own-phase neighbours lie nearly on a line (a thin front, a deposit's edge, a
    narrow flume's few nodes across). There ``M`` is near-singular and the gradient across the
    line is fitted to the velocities' scatter over a tiny offset: on Yu Tung-like such gradients
    put 1e6-1e8 m/s into the drag (``drag_exchange``'s offset ``Gbar (x_j - x_i)``). The plain
    difference ``v_j - v_i`` is used there instead (the uncorrected drag: a local diffusion,
    but bounded). The test does not depend on the axes: it also holds where ``det(M) <= 0.25
    mxx myy`` (the neighbours' offsets correlated, a line at an angle to the axes; since
    ``mxx myy <= (tr(M) / 2)^2``) and where a line along x or y has a tiny scatter across it
    (``mxy`` = 0, ``myy`` ~ 0), which the correlation alone does not see.

    2D edge guard (``edge`` > 0; ``substeps.Drag`` passes ``LSQ_EDGE_MAX`` = 0.2 in 2D, 0 in
    1D): ``G[i] = 0`` also where the own-phase neighbours are one-sided, their kernel-weighted
    centroid ``|sum_j W_ij d_ij| / sum_j W_ij`` more than ``edge h_i`` from node i (measured on a
    0.5 m lattice, h = 0.65 m: 0 inside, 0.02-0.03 h on the row next to a straight edge, 0.38 h
    on the edge's row, 0.67 h at a corner): a front, a lateral edge. There the
    one-sided fit takes the phases' relative velocity for the flow's own velocity difference
    (a fluid node slipping ahead of the solid front is fitted as a stretching fluid field), the
    offset ``Gbar (x_j - x_i)`` cancels the slip, and the drag stops holding the phases
    together: with the guards above only, two fluid nodes left Yu Tung-like's solid front (111
    m ahead at 15 s, 49 m/s against the solid's 30 m/s), and a fluid node at the lateral corner
    of a locked block on a 25 deg plane ran free (15.4 m ahead;
    tests/verification/test_two_phase_front_2d.py). With G = 0 at the edges the drag there is
    the uncorrected one (its local diffusion holds the front together, as before the
    correction); the interior keeps the local relative velocity. Neither the mixture's
    gradient (both phases' neighbours: 13.5 m) nor the solid phase's field (``carrier`` = 0:
    11.2 m) held that block's front without it (docs/accuracy-vs-cost.md)."""
    sup = support(kernel_id)
    for i in prange(nreal):
        G[i, 0, 0] = 0.0
        G[i, 0, 1] = 0.0
        G[i, 1, 0] = 0.0
        G[i, 1, 1] = 0.0
        if not active[i]:
            continue
        mxx = 0.0
        mxy = 0.0
        myy = 0.0
        bxx = 0.0
        bxy = 0.0
        byx = 0.0
        byy = 0.0
        a0 = 0.0
        ax = 0.0
        ay = 0.0
        mss = 0.0
        mxs = 0.0
        mys = 0.0
        bxs = 0.0
        bys = 0.0
        for k in range(off[i], off[i + 1]):
            j = nbr[k]
            if j >= nreal or phase[j] != (phase[i] if carrier < 0 else carrier) or not active[j]:
                continue
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            r2 = dx * dx + dy * dy
            hsm_ij = 0.5 * (hsm[i] + hsm[j])
            if r2 >= (sup * hsm_ij) ** 2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            wk, dw = W_dW(kernel_id, r, hsm_ij, dim)
            w = -dw / r
            if w <= 0.0:
                continue
            a0 += wk
            ax += wk * dx
            ay += wk * dy
            dvx = v[j, 0] - v[i, 0]
            dvy = v[j, 1] - v[i, 1]
            mxx += w * dx * dx
            mxy += w * dx * dy
            myy += w * dy * dy
            bxx += w * dvx * dx
            bxy += w * dvx * dy
            byx += w * dvy * dx
            byy += w * dvy * dy
            if phase[j] != phase[i]:  # (carrier >= 0 only) the intercept's sums
                mss += w
                mxs += w * dx
                mys += w * dy
                bxs += w * dvx
                bys += w * dvy
        if mss > 0.0:
            # node i of the other phase: v_j - v_i = a + G d_ij, the intercept a eliminated (its
            # Schur complement): M - m m^T / m0, B - b m^T / m0
            mxx -= mxs * mxs / mss
            mxy -= mxs * mys / mss
            myy -= mys * mys / mss
            bxx -= bxs * mxs / mss
            bxy -= bxs * mys / mss
            byx -= bys * mxs / mss
            byy -= bys * mys / mss
        if dim == 1:
            if mxx > 0.0:
                G[i, 0, 0] = bxx / mxx
            continue
        if edge > 0.0 and not math.sqrt(ax * ax + ay * ay) <= edge * hsm[i] * a0:
            continue  # one-sided neighbours (a front, an edge): G = 0
        det = mxx * myy - mxy * mxy
        htr = 0.5 * (mxx + myy)  # tr(M) / 2
        if not det > LSQ_DET_MIN * htr * htr or not det > 0.0:
            continue
        ixx = myy / det
        ixy = -mxy / det
        iyy = mxx / det
        G[i, 0, 0] = bxx * ixx + bxy * ixy
        G[i, 0, 1] = bxx * ixy + bxy * iyy
        G[i, 1, 0] = byx * ixx + byy * ixy
        G[i, 1, 1] = byx * ixy + byy * iyy


@njit(parallel=True, nogil=True, fastmath=False, cache=True)
def drag_exchange(x, v, v0, forced, G, limit, mass, active, nreal, k_tot, F_tot, F_max, dt, off, pj, k_pair, cnt,
                  dv, impulse):
    """dv[i] = sum_j J_ij / m_i; impulse[i] = sum_j J_ij (for the conservation check).

    ``v`` are the velocities after the step's other forces, ``v0`` those at its start. With
    ``forced`` the other forces' change of the pair's relative velocity over the step,
    ``dw = w - w0``, is taken as a constant forcing under the drag, and the pair's relative
    velocity is integrated exactly: ``dw/dt = dw/dt_other - lambda w`` gives
    ``w(dt) = w0 exp(-x) + dw (1 - exp(-x)) / x`` (``x = lambda dt``), i.e.
    ``J = K [w0 phi + dw psi]`` with ``phi = (1 - exp(-x)) / lambda`` and
    ``psi = (dt - phi) / x``. So a phase held back by its basal friction drifts from the other at
    the closed-form rate ``a tau`` (``a`` the friction's relative deceleration, ``tau = 1/lambda``)
    for any dt, not ``a dt exp(-x) / (1 - exp(-x))`` (the drag applied after the forces: no drift
    at all once dt >> tau). Without ``forced`` (``v0`` unused) ``J = K w phi``: the relaxation
    of the relative velocity ``w`` alone.

    The pair's relative velocity is the local one, ``w_ij = v_j - v_i - Gbar_ij (x_j - x_i)``
    with ``Gbar_ij`` the mean of the velocity gradients ``G`` at the two nodes
    (``velocity_gradient``; ``substeps.Drag``: each node's own phase's in 1D, the mean of
    ``v_w - v_s`` at x_i and at x_j, each phase's velocity carried to the other node linearly;
    in 2D the solid phase's field's at both nodes, the solid's velocity carried from x_i to x_j
    by the trapezoidal rule, so that the phases' slip cannot enter the offset). ``v_j - v_i`` alone also holds the flow's own velocity
    difference over the pair's distance, and a stiff drag relaxing it averages each phase's
    velocity over the kernel at every step: a viscosity that held a locked, frictionless
    two-phase dam break 30 % behind Ritter's front. ``w_ji = -w_ij``: the exchange stays
    equal and opposite. Pass ``G = 0`` for the uncorrected difference.

    The drag is that of thesis eq. 3.174, ``C h (v_w - v_s)``: a force on the relative velocity
    of the two phases *at the same point*. Relaxing the raw ``v_j - v_i`` of a solid and a
    fluid node a kernel length apart instead, a locked drag (tau << dt) moves every node most of
    the way to the other phase's kernel mean at every step, whatever dt: a numerical velocity
    diffusion of about h^2 / dt that grows as dt shrinks (2D Yu Tung-like's runout 514 / 530 /
    558 m at CFL 0.25 / 0.125 / 0.0625, docs/accuracy-vs-cost.md). The offset takes it out.

    With ``limit`` (``substeps.Drag`` sets it in 2D) each pair's offset ``o = Gbar_ij (x_j - x_i)``
    is scaled down to at most the raw difference's length, ``|o| <= |v_j - v_i|`` (direction
    kept): the offset can only remove the pair's own velocity difference, never add a larger
    one. A 2D least-squares gradient that ``velocity_gradient``'s guard lets through can still be
    poor where the neighbours are few, and a gradient guarded by ``det(M) <= 0.25 mxx myy``
    alone spiked a node to 56-1412 m/s on Yu Tung-like. With the limit ``|w_ij| <= 2 |v_j -
    v_i|``: a pair's exchange is never more than twice the uncorrected one's. For a smooth field
    it does not bind (``u = U sin(k x)`` with exact gradients: ``|o| / |v_j - v_i| = (k d / 2)
    cot(k d / 2) < 1``). In 1D (``limit`` false) the offset is not limited: one neighbour each
    side fits the 1D gradient well, and the 1D dam breaks stay as they were."""
    for i in prange(nreal):
        dv[i, 0] = 0.0
        dv[i, 1] = 0.0
        impulse[i, 0] = 0.0
        impulse[i, 1] = 0.0
        if not active[i] or k_tot[i] <= 0.0:
            continue
        jx = 0.0
        jy = 0.0
        li = k_tot[i] / mass[i]
        for k in range(off[i], off[i] + cnt[i]):
            j = pj[k]
            if k_tot[j] <= 0.0:
                continue
            k_ij = k_pair[k]
            lam_ij = li + k_tot[j] / mass[j]
            z = lam_ij * dt
            if z > 1e-12:
                phi = -math.expm1(-z) / lam_ij
                psi = (dt - phi) / z
            else:
                phi = dt
                psi = 0.5 * dt
            # symmetric limiter: no pair moves its nodes past each other (the pair's
            # impulse is scaled by 1 / max(1, Fmax_i, Fmax_j); 1 in uniform interiors)
            ff = max(F_max[i], F_max[j])
            if ff > 1.0:
                phi /= ff
                psi /= ff
            # the flow's own velocity difference over the pair's distance, not relaxed
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            ox = 0.5 * ((G[i, 0, 0] + G[j, 0, 0]) * dx + (G[i, 0, 1] + G[j, 0, 1]) * dy)
            oy = 0.5 * ((G[i, 1, 0] + G[j, 1, 0]) * dx + (G[i, 1, 1] + G[j, 1, 1]) * dy)
            rx = v[j, 0] - v[i, 0]
            ry = v[j, 1] - v[i, 1]
            if limit:
                # |o| <= |v_j - v_i| (symmetric in i, j: the exchange stays equal and opposite)
                o2 = ox * ox + oy * oy
                r2 = rx * rx + ry * ry
                if o2 > r2:
                    sc = math.sqrt(r2 / o2)
                    ox *= sc
                    oy *= sc
            wx = rx - ox
            wy = ry - oy
            if forced:
                w0x = v0[j, 0] - v0[i, 0] - ox
                w0y = v0[j, 1] - v0[i, 1] - oy
                jx += k_ij * (w0x * phi + (wx - w0x) * psi)
                jy += k_ij * (w0y * phi + (wy - w0y) * psi)
            else:
                jx += k_ij * wx * phi
                jy += k_ij * wy * phi
        impulse[i, 0] = jx
        impulse[i, 1] = jy
        dv[i, 0] = jx / mass[i]
        dv[i, 1] = jy / mass[i]


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def porosity_rate(x, v, vol, hsm, phase, active, nreal, H_mix, por, kernel_id, dim, scale, off, nbr, w, rate):
    """The skeleton's porosity rate at the solid nodes, from the fluid's flux through it.

    With ``h_s``, ``h_w`` each conserved (``dh_a/dt + div(h_a v_a) = 0``) and ``n = h_w / h``,
    following the solid ``D_s n / Dt = -(1 - n) / h div(h_w (v_w - v_s))``: the porosity
    changes only where the fluid moves relative to the skeleton (the third term of eq. 4.53,
    ``-E_m / (1 - n) dn/dt``, is the skeleton's volumetric strain). Pass 1: the relative
    velocity ``w_j = v_j - v_s(x_j)`` at the fluid nodes (the Shepard mean of the solid
    neighbours' velocity); pass 2: ``div(h_w w)`` at the solid nodes by the SPH divergence
    ``sum_j M_j w_j . grad_i W_ij`` over the fluid neighbours (ghosts excluded). Its error
    scales with ``w``, so phases moving together give a zero rate, not the difference of two
    kernel sums of different normalization (whose noise times E_m swamps the overburden).
    ``w`` (N, 2) is scratch; ``rate`` (N,) is written (0 at fluid and inactive nodes)."""
    sup = support(kernel_id)
    for j in prange(nreal):
        w[j, 0] = 0.0
        w[j, 1] = 0.0
        if not active[j] or phase[j] == 0:
            continue
        sw = 0.0
        sx = 0.0
        sy = 0.0
        for k in range(off[j], off[j + 1]):
            i = nbr[k]
            if i >= nreal or phase[i] != 0 or not active[i]:
                continue
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            r2 = dx * dx + dy * dy
            hsm_ij = 0.5 * (hsm[i] + hsm[j])
            if r2 >= (sup * hsm_ij) ** 2:
                continue
            ww = vol[i] * W(kernel_id, math.sqrt(r2), hsm_ij, dim)
            sw += ww
            sx += ww * v[i, 0]
            sy += ww * v[i, 1]
        if sw > 0.0:
            w[j, 0] = v[j, 0] - sx / sw
            w[j, 1] = v[j, 1] - sy / sw
    for i in prange(nreal):
        rate[i] = 0.0
        if not active[i] or phase[i] != 0 or H_mix[i] <= 0.0:
            continue
        s = 0.0
        for k in range(off[i], off[i + 1]):
            j = nbr[k]
            if j >= nreal or phase[j] == 0 or not active[j]:
                continue
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            r2 = dx * dx + dy * dy
            hsm_ij = 0.5 * (hsm[i] + hsm[j])
            if r2 >= (sup * hsm_ij) ** 2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            _, dw = W_dW(kernel_id, r, hsm_ij, dim)
            s += vol[j] * (w[j, 0] * dx + w[j, 1] * dy) * dw / r
        rate[i] = -(1.0 - por[i]) * s * scale / H_mix[i]


@njit(cache=True, nogil=True)
def step_mean_factor(por, phase, active, law_id, dparams, rho_s, rho_w, dt, out):
    """At the solid nodes, the mean over a step of the relative velocity under the drag over its
    value at the start: ``(1 - exp(-z)) / z`` with ``z = dt / tau``, ``1/tau = C(n) (1/((1-n)
    rho_s) + 1/(n rho_w))`` (the exact decay of ``relax_pair``, uniform fields); 1 without a
    drag law (``law_id < 0``) and at fluid or inactive nodes. It tends to 1 for a loose drag
    (tau >> dt) and to tau / dt for a stiff one, where the phases lock within the step."""
    for i in range(por.shape[0]):
        out[i] = 1.0
        if law_id < 0 or phase[i] != 0 or not active[i]:
            continue
        n = _clip_por(por[i])
        z = relax_rate((1.0 - n) * rho_s, n * rho_w, drag_coeff(law_id, n, dparams)) * dt
        if z > 1e-12:
            out[i] = -math.expm1(-z) / z
