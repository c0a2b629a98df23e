"""The SPH sums of one right-hand-side evaluation (gather-only, prange over particles).

Arrays hold the real particles first (``nreal`` of them) followed by wall ghosts.
``depth``: the normalized (Shepard) height of eq. 4.80, or plain summation (eq. 4.65).
``pressure_forces``: the symmetric (2nd) form of eq. 4.66 with depth-integrated pressure
per unit density ``P = 1/2 g_p H^2`` (so ``P/H^2 = g_p/2``), Monaghan artificial
viscosity, the SPH continuity rate ``dH/dt = sum_j M_j (v_i - v_j).gradW_ij``, and the
largest relative speed to a neighbour (for the CFL condition, eq. 4.76).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from engine.kernels import W, dWdr, support


@njit(parallel=True, fastmath=True, cache=True)
def depth(x, M, inv_prev, hsm, active, nreal, kernel_id, dim, shepard, scale,
          start, index, xmin, ymin, size, ncx, ncy, reach, out, out_sum, nbr, nnb):
    """out = sum_j M_j W_ij / sum_j inv_prev_j W_ij (Shepard, eq. 4.80) or the plain sum
    (eq. 4.65) times ``scale``; out_sum always receives the plain sum times ``scale``
    (``scale`` = 1 / the kernel's lattice sum, so a uniform layer reads its true depth);
    inv_prev_j = M_j / H_j of the previous plain summation (the partition-of-unity weights).
    The neighbours j != i within the support are written to nbr[i, :nnb[i]] for
    ``pressure_forces`` (nnb may exceed nbr.shape[1]: the caller then enlarges nbr and
    calls again)."""
    sup = support(kernel_id)
    cap = nbr.shape[1]
    for i in prange(nreal):
        if not active[i]:
            out[i] = 0.0
            out_sum[i] = 0.0
            nnb[i] = 0
            continue
        xi = x[i, 0]
        yi = x[i, 1]
        hi = hsm[i]
        ix = int(math.floor((xi - xmin) / size))
        iy = int(math.floor((yi - ymin) / size))
        num = 0.0
        den = 0.0
        cnt = 0
        for cy in range(max(iy - reach, 0), min(iy + reach + 1, ncy)):
            for cx in range(max(ix - reach, 0), min(ix + reach + 1, ncx)):
                cc = cy * ncx + cx
                for k in range(start[cc], start[cc + 1]):
                    j = index[k]
                    dx = xi - x[j, 0]
                    dy = yi - x[j, 1]
                    r2 = dx * dx + dy * dy
                    hij = 0.5 * (hi + hsm[j])
                    rs = sup * hij
                    if r2 < rs * rs:
                        w = W(kernel_id, math.sqrt(r2), hij, dim)
                        num += M[j] * w
                        den += inv_prev[j] * w
                        if j != i:
                            if cnt < cap:
                                nbr[i, cnt] = j
                            cnt += 1
        nnb[i] = cnt
        out_sum[i] = num * scale
        if shepard and den > 0.0:
            out[i] = num / den
        else:
            out[i] = num * scale


@njit(parallel=True, fastmath=True, cache=True)
def pressure_forces(x, v, M, H, hsm, gp, cw, active, nreal, kernel_id, dim, alpha,
                    nbr, nnb, acc, dHdt, vrel):
    """acc[i] = -sum_j M_j (P_i/H_i^2 + P_j/H_j^2 + Pi_ij) gradW_ij (generalized plan force)
    over the neighbour list of ``depth``; cw = sqrt(g_p H), the wave speed of the artificial
    viscosity."""
    for i in prange(nreal):
        acc[i, 0] = 0.0
        acc[i, 1] = 0.0
        dHdt[i] = 0.0
        vrel[i] = 0.0
        if not active[i] or H[i] <= 0.0:
            continue
        xi = x[i, 0]
        yi = x[i, 1]
        vxi = v[i, 0]
        vyi = v[i, 1]
        pi_ = 0.5 * gp[i]
        ci = cw[i]
        hi = hsm[i]
        Hi = H[i]
        ax = 0.0
        ay = 0.0
        dh = 0.0
        vr = 0.0
        for k in range(nnb[i]):
            j = nbr[i, k]
            Hj = H[j]
            if Hj <= 0.0:
                continue
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            r2 = dx * dx + dy * dy
            if r2 == 0.0:
                continue
            hij = 0.5 * (hi + hsm[j])
            r = math.sqrt(r2)
            dw = dWdr(kernel_id, r, hij, dim) / r
            gx = dw * dx
            gy = dw * dy
            dvx = vxi - v[j, 0]
            dvy = vyi - v[j, 1]
            term = pi_ + 0.5 * gp[j]
            vdotr = dvx * dx + dvy * dy
            if vdotr < 0.0 and alpha > 0.0:
                mu = hij * vdotr / (r2 + 0.01 * hij * hij)
                term -= alpha * (ci + cw[j]) * mu / (Hi + Hj)
            mj = M[j]
            ax -= mj * term * gx
            ay -= mj * term * gy
            dh += mj * (dvx * gx + dvy * gy)
            s2 = dvx * dvx + dvy * dvy
            if s2 > vr:
                vr = s2
        acc[i, 0] = ax
        acc[i, 1] = ay
        dHdt[i] = dh
        vrel[i] = math.sqrt(vr)


@njit(parallel=True, fastmath=True, cache=True)
def interpolate(x, nq, xs, M, hsm, values, kernel_id, dim,
                start, index, xmin, ymin, size, ncx, ncy, reach, out_sum, out_w):
    """At query points x[:nq]: out_sum = sum_j M_j W values_j ; out_w = sum_j M_j W."""
    sup = support(kernel_id)
    nv = values.shape[1]
    for i in prange(nq):
        for c in range(nv):
            out_sum[i, c] = 0.0
        out_w[i] = 0.0
        xi = x[i, 0]
        yi = x[i, 1]
        ix = int(math.floor((xi - xmin) / size))
        iy = int(math.floor((yi - ymin) / size))
        for cy in range(max(iy - reach, 0), min(iy + reach + 1, ncy)):
            for cx in range(max(ix - reach, 0), min(ix + reach + 1, ncx)):
                if cx < 0 or cy < 0:
                    continue
                cc = cy * ncx + cx
                for k in range(start[cc], start[cc + 1]):
                    j = index[k]
                    dx = xi - xs[j, 0]
                    dy = yi - xs[j, 1]
                    r = math.sqrt(dx * dx + dy * dy)
                    if r < sup * hsm[j]:
                        w = M[j] * W(kernel_id, r, hsm[j], dim)
                        out_w[i] += w
                        for c in range(nv):
                            out_sum[i, c] += w * values[j, c]


@njit(cache=True)
def wall_ghosts(x, v, M, H, hsm, active, nreal, walls, sup):
    """Mirror ghosts of real particles within the support of straight wall segments.

    walls: (nw, 4) segments (x0, y0, x1, y1). A ghost is the mirror image of a particle
    across the wall line, with its normal velocity reversed (free slip).
    Returns (src, gx, gv) with src the index of the real particle mirrored.
    """
    nw = walls.shape[0]
    cap = 16
    src = np.empty(cap, np.int64)
    gx = np.empty((cap, 2))
    gv = np.empty((cap, 2))
    n = 0
    for w in range(nw):
        ax_, ay_, bx, by = walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]
        tx = bx - ax_
        ty = by - ay_
        L = math.sqrt(tx * tx + ty * ty)
        if L == 0.0:
            continue
        tx /= L
        ty /= L
        nx_ = -ty
        ny_ = tx
        for i in range(nreal):
            if not active[i]:
                continue
            rx = x[i, 0] - ax_
            ry = x[i, 1] - ay_
            d = rx * nx_ + ry * ny_
            s = rx * tx + ry * ty
            rad = sup * hsm[i]
            if abs(d) >= rad or s < -rad or s > L + rad:
                continue
            if n == cap:
                cap *= 2
                src2 = np.empty(cap, np.int64)
                gx2 = np.empty((cap, 2))
                gv2 = np.empty((cap, 2))
                src2[:n] = src[:n]
                gx2[:n] = gx[:n]
                gv2[:n] = gv[:n]
                src, gx, gv = src2, gx2, gv2
            src[n] = i
            gx[n, 0] = x[i, 0] - 2.0 * d * nx_
            gx[n, 1] = x[i, 1] - 2.0 * d * ny_
            vn = v[i, 0] * nx_ + v[i, 1] * ny_
            gv[n, 0] = v[i, 0] - 2.0 * vn * nx_
            gv[n, 1] = v[i, 1] - 2.0 * vn * ny_
            n += 1
    return src[:n], gx[:n], gv[:n]


@njit(cache=True)
def enforce_walls(x_old, x_new, v, active, walls):
    """Particles that crossed a wall segment within the step are put back and lose the
    velocity component into the wall (no flow through walls)."""
    nw = walls.shape[0]
    for i in range(x_new.shape[0]):
        if not active[i]:
            continue
        for w in range(nw):
            ax_, ay_, bx, by = walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]
            tx = bx - ax_
            ty = by - ay_
            L = math.sqrt(tx * tx + ty * ty)
            if L == 0.0:
                continue
            tx /= L
            ty /= L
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
