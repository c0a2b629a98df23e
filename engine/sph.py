"""The SPH sums of one right-hand-side evaluation (gather-only, prange over particles).

Arrays hold the real particles first (``nreal`` of them) followed by wall ghosts
(``engine/neighbours.py``). ``depth``: the normalized (Shepard) height of eq. 4.80, or plain
summation (eq. 4.65), over the Verlet list; ``pressure_forces``: the symmetric (2nd) form of eq. 4.66 with depth-integrated pressure
per unit density ``P = 1/2 g_p H^2`` (so ``P/H^2 = g_p/2``), Monaghan artificial
viscosity, the SPH continuity rate ``dH/dt = sum_j M_j (v_i - v_j).gradW_ij``, and the
largest relative speed to a neighbour (for the CFL condition, eq. 4.76); ``mix_velocities``,
the optional lateral momentum exchange (``numerics.velocity_mixing``, docs/lateral-spreading.md).
"""

from __future__ import annotations

import math

from numba import njit, prange

from engine.kernels import W, W_dW, support
from engine.neighbours import wall_frame


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def depth(x, vol, inv, hsm, active, nreal, kernel_id, dim, shepard, scale, off, nbr,
          H, Hsum, cnt, pj, pdx, pdy, pdw):
    """H = sum_j M_j W_ij / sum_j inv_prev_j W_ij (Shepard, eq. 4.80) or the plain sum
    (eq. 4.65) times ``scale``; Hsum always receives the plain sum times ``scale``
    (``scale`` = 1 / the kernel's lattice sum, so a uniform layer reads its true depth);
    inv_prev_j = M_j / H_j of the previous plain summation (the partition-of-unity weights).
    The sum runs over node i itself and its Verlet list ``nbr[off[i]:off[i+1]]``; the pairs
    inside the support are kept for ``pressure_forces`` in ``pj, pdx, pdy, pdw`` (index,
    x_i - x_j, dW/dr / r) at ``off[i] : off[i] + cnt[i]``."""
    sup = support(kernel_id)
    for i in prange(nreal):
        cnt[i] = 0
        if not active[i]:
            H[i] = 0.0
            Hsum[i] = 0.0
            continue
        x_i = x[i, 0]
        y_i = x[i, 1]
        hsm_i = hsm[i]
        w0 = W(kernel_id, 0.0, hsm_i, dim)
        num = vol[i] * w0
        den = inv[i] * w0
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
            if r2 < rs * rs:
                r = math.sqrt(r2)
                w, dw = W_dW(kernel_id, r, hsm_ij, dim)
                num += vol[j] * w
                den += inv[j] * w
                pj[c] = j
                pdx[c] = dx
                pdy[c] = dy
                pdw[c] = dw / r if r > 0.0 else 0.0
                c += 1
        cnt[i] = c - off[i]
        Hsum[i] = num * scale
        if shepard and den > 0.0:
            H[i] = num / den
        else:
            H[i] = num * scale


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def pressure_forces(v, vol, H, hsm, gp, cw, active, nreal, alpha, off, cnt, pj, pdx, pdy, pdw,
                    acc, dHdt, vrel):
    """acc[i] = -sum_j M_j (P_i/H_i^2 + P_j/H_j^2 + Pi_ij) gradW_ij (generalized plan force)
    over the pairs kept by ``depth``; cw = sqrt(g_p H), the wave speed of the artificial
    viscosity; dHdt the SPH continuity rate, vrel the largest relative speed to a neighbour."""
    for i in prange(nreal):
        acc[i, 0] = 0.0
        acc[i, 1] = 0.0
        dHdt[i] = 0.0
        vrel[i] = 0.0
        if not active[i] or H[i] <= 0.0:
            continue
        vxi = v[i, 0]
        vyi = v[i, 1]
        pi_ = 0.5 * gp[i]
        cw_i = cw[i]
        hsm_i = hsm[i]
        H_i = H[i]
        ax = 0.0
        ay = 0.0
        dh = 0.0
        vr = 0.0
        for k in range(off[i], off[i] + cnt[i]):
            j = pj[k]
            H_j = H[j]
            if H_j <= 0.0:
                continue
            dx = pdx[k]
            dy = pdy[k]
            r2 = dx * dx + dy * dy
            if r2 == 0.0:
                continue
            hsm_ij = 0.5 * (hsm_i + hsm[j])
            dw = pdw[k]
            gx = dw * dx
            gy = dw * dy
            dvx = vxi - v[j, 0]
            dvy = vyi - v[j, 1]
            term = pi_ + 0.5 * gp[j]
            vdotr = dvx * dx + dvy * dy
            if vdotr < 0.0 and alpha > 0.0:
                mu_ij = hsm_ij * vdotr / (r2 + 0.01 * hsm_ij * hsm_ij)
                term -= alpha * (cw_i + cw[j]) * mu_ij / (H_i + H_j)
            vol_j = vol[j]
            ax -= vol_j * term * gx
            ay -= vol_j * term * gy
            dh += vol_j * (dvx * gx + dvy * gy)
            s2 = dvx * dvx + dvy * dvy
            if s2 > vr:
                vr = s2
        acc[i, 0] = ax
        acc[i, 1] = ay
        dHdt[i] = dh
        vrel[i] = math.sqrt(vr)


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def mix_velocities(x, v, vol, H, hsm, active, phase, nreal, kernel_id, dim, c_lat, dt, off, nbr, out):
    """Velocity mixing, implicit over dt (the sub-grid lateral momentum exchange):

        vbar_i = sum_j A_j W_ij v_j / sum_j A_j W_ij,   f_i = c_lat |vbar_i - v_i| dt / l_i,
        out_i  = (v_i + f_i vbar_i) / (1 + f_i)

    over node i itself and the active nodes of its phase in its Verlet list ``nbr[off[i]:
    off[i+1]]`` within the kernel support (wall ghosts left out); A_j = M_j / H_j the node's
    plan area (1D: its length), l_i = A_i^(1/dim). The relaxation rate c_lat |vbar - v| / l
    is AvaFrame com1DFA's artificial viscosity (viscOption = 1, c_lat its subgridMixingFactor);
    the implicit form moves v_i toward vbar_i and never past it, at any dt."""
    sup = support(kernel_id)
    for i in prange(nreal):
        vxi = v[i, 0]
        vyi = v[i, 1]
        out[i, 0] = vxi
        out[i, 1] = vyi
        if not active[i] or H[i] <= 0.0 or c_lat <= 0.0:
            continue
        x_i = x[i, 0]
        y_i = x[i, 1]
        hsm_i = hsm[i]
        area_i = vol[i] / H[i]
        w = area_i * W(kernel_id, 0.0, hsm_i, dim)
        sw = w
        sx = w * vxi
        sy = w * vyi
        for k in range(off[i], off[i + 1]):
            j = nbr[k]
            if j >= nreal or not active[j] or phase[j] != phase[i] or H[j] <= 0.0:
                continue
            dx = x_i - x[j, 0]
            dy = y_i - x[j, 1]
            r = math.sqrt(dx * dx + dy * dy)
            hsm_ij = 0.5 * (hsm_i + hsm[j])
            if r >= sup * hsm_ij:
                continue
            w = vol[j] / H[j] * W(kernel_id, r, hsm_ij, dim)
            sw += w
            sx += w * v[j, 0]
            sy += w * v[j, 1]
        if sw <= 0.0:
            continue
        bx = sx / sw
        by = sy / sw
        du = math.sqrt((bx - vxi) ** 2 + (by - vyi) ** 2)
        li = area_i if dim == 1 else math.sqrt(area_i)
        f = c_lat * du * dt / li
        out[i, 0] = (vxi + f * bx) / (1.0 + f)
        out[i, 1] = (vyi + f * by) / (1.0 + f)


@njit(cache=True, nogil=True)
def enforce_walls(x_old, x_new, v, active, walls):
    """Particles that crossed a wall segment within the step are put back and lose the
    velocity component into the wall (no flow through walls)."""
    nw = walls.shape[0]
    for i in range(x_new.shape[0]):
        if not active[i]:
            continue
        for w in range(nw):
            ax_, ay_, tx, ty, L = wall_frame(walls, w)
            if L == 0.0:
                continue
            nx_ = -ty
            ny_ = tx
            d0 = (x_old[i, 0] - ax_) * nx_ + (x_old[i, 1] - ay_) * ny_
            d1 = (x_new[i, 0] - ax_) * nx_ + (x_new[i, 1] - ay_) * ny_
            if d0 == 0.0 or d0 * d1 > 0.0:
                continue
            # crossing point along the wall
            f = d0 / (d0 - d1)
            s = ((x_old[i, 0] + f * (x_new[i, 0] - x_old[i, 0])) - ax_) * tx + \
                ((x_old[i, 1] + f * (x_new[i, 1] - x_old[i, 1])) - ay_) * ty
            if s < 0.0 or s > L:
                continue
            side = 1.0 if d0 > 0.0 else -1.0
            eps = 1e-6 * L if 1e-6 * L < 1e-4 else 1e-4
            # put back on the original side, just off the wall
            x_new[i, 0] -= (d1 - side * eps) * nx_
            x_new[i, 1] -= (d1 - side * eps) * ny_
            vn = v[i, 0] * nx_ + v[i, 1] * ny_
            if vn * side < 0.0:
                v[i, 0] -= vn * nx_
                v[i, 1] -= vn * ny_
