"""Finite-difference pore-pressure columns of the SPH-FD model (thesis eq. 4.53; docs/model.md section 6.2).

Every SPH node ``i`` carries a vertical 1D grid of ``nz`` points on the normalized depth
``zeta = x3 / h`` in [0, 1]: ``k = 0`` is the base (zeta = 0), ``k = nz - 1`` the free
surface (zeta = 1), uniform spacing ``dzeta = 1 / (nz - 1)``. The grid holds the excess
pore pressure ``p[i, k]`` (Pa) and stretches with the depth ``h`` (updated Lagrangian
reference configuration, thesis section 4.6.1), so in the node's frame eq. 4.53 reads::

    dp/dt = rho' g_n (dh/dt) (1 - zeta) + (c_v / h^2) d2p/dzeta2 - E_m / (1 - n) dn/dt

Boundary conditions
    * surface (k = nz - 1): ``p = 0``;
    * base, impermeable terrain: zero flux ``dp/dzeta = 0``, second-order ghost node
      ``p[-1] = p[1]``, i.e. the base row of the Laplacian is ``2 (p[1] - p[0]) / dzeta^2``;
    * base over a permeable zone / drainage rack (``drained[i]``): total basal pore
      pressure zero, i.e. excess ``p[0] = -rho_w g_n h`` (thesis eq. 5.2), imposed at the
      new time level.

Time discretization of one step ``dt`` (``r = c_v dt / (h_new^2 dzeta^2)``, ``L`` the
discrete operator above, ``S`` the source increment of the step)::

    p_new - p_old = r [theta L p_new + (1 - theta) L p_old] + S

* ``S_k = rho'g (h_new - h_old)(1 - zeta_k) + E_m ln((1 - n_new) / (1 - n_old))``. The first
  term is the height-change source integrated over the step; the second is the exact
  integral over the step of ``-E_m / (1 - n) dn/dt`` (equal to ``-E_m (n_new - n_old) /
  (1 - n)`` to second order in ``n_new - n_old``, and path independent).
* ``scheme = FTCS`` (0): theta = 0, the thesis's explicit scheme (section 4.8.1); stable and
  monotone only for ``r <= 1/2``, i.e. ``dt <= h^2 dzeta^2 / (2 c_v)`` (``ftcs_stable_dt``).
  A step with ``r > 1/2`` is sub-cycled: ``m = ceil(2 r)`` FTCS sub-steps of ``r / m``, each
  with ``1/m`` of the step's sources (the drained base imposed at each), so the column keeps
  the explicit scheme at a stable step whatever the SPH step is. Beyond ``FTCS_MAX_SUB`` = 64
  sub-steps (``r > 32``: a column that relaxes within the step, the thin edge of a flow) the
  step is implicit Euler, which takes it to the same equilibrium at one solve.
* ``scheme = THETA`` (1): the theta scheme with the ``theta`` given, honoured as is
  (0.5 Crank-Nicolson, 1 implicit Euler); one tridiagonal (Thomas) solve per node.
  Crank-Nicolson is unconditionally stable but oscillates for ``r > 1`` on a step start.
* ``scheme = AUTO`` (2), per node:
    - ``r <= 1/2``: FTCS;
    - else ``r (1 - theta) <= 1/2``: the theta scheme with the ``theta`` given
      (for Crank-Nicolson: ``1/2 < r <= 1``);
    - else: implicit Euler (theta = 1, L-stable).
  The rule is the positivity (discrete maximum principle) bound of the theta scheme:
  the implicit matrix ``I - theta r L`` is always an M-matrix, the explicit matrix
  ``I + (1 - theta) r L`` has non-negative entries iff ``2 r (1 - theta) <= 1``. Inside it
  the new column is a non-negative combination of the old column, the boundary values and
  the source, so no step start (the drained Dirichlet jump included) can oscillate: with
  non-negative sources ``min(p_new) >= min(min(p_old), p_base)``, for any ``c_v``, ``h``
  and ``dt``.

Columns with ``h_new < H_MIN`` (1 micrometre) are set to their equilibrium (zero, or the
drained linear profile ``-rho_w g_n h_new (1 - zeta)``) and skipped.

All kernels are Numba ``@njit(cache=True, nogil=True)``, gather-only over nodes, and write into
``out=`` arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# scheme ids of fd_step
FTCS = 0
THETA = 1
AUTO = 2

# Columns thinner than this (m) are set to equilibrium and skipped.
H_MIN = 1.0e-6

# FTCS steps with r > 1/2 are sub-cycled into at most this many sub-steps; beyond (a column
# whose diffusion time h^2 / c_v is below dt / 32: it relaxes within the step) implicit Euler.
FTCS_MAX_SUB = 64

# Nodes per parallel chunk: the two scratch columns are allocated once per chunk.
_CHUNK = 64


@njit(cache=True, nogil=True)
def _explicit_rhs(p_row, r_exp, s_h, s_n, drained, p_base, dz, d):
    """d = p_old + r_exp L p_old + S on rows 0..nz-2 (row 0 replaced by p_base if drained).

    ``r_exp = (1 - theta) r``; ``s_h = rho'g (h_new - h_old)``; ``s_n`` the porosity source.
    The surface row (p = 0) is implied and not stored.
    """
    nz = p_row.shape[0]
    m = nz - 1
    if drained:
        d[0] = p_base
    else:
        p1 = p_row[1] if m > 1 else 0.0
        d[0] = p_row[0] + 2.0 * r_exp * (p1 - p_row[0]) + s_h + s_n
    for k in range(1, m):
        pk = p_row[k]
        pup = p_row[k + 1] if k + 1 < m else 0.0
        d[k] = pk + r_exp * (p_row[k - 1] - 2.0 * pk + pup) + s_h * (1.0 - k * dz) + s_n


@njit(cache=True, nogil=True)
def _thomas_into(r_imp, drained, cp, d, out_row):
    """Solve (I - r_imp L) x = d on rows 0..nz-2 with x[nz-1] = 0 (Thomas); write out_row.

    Rows: base ``(1 + 2 r_imp) x0 - 2 r_imp x1`` (impermeable) or ``x0`` (drained);
    interior ``-r_imp x_{k-1} + (1 + 2 r_imp) x_k - r_imp x_{k+1}``. The matrix is a
    diagonally dominant M-matrix: no pivoting needed, and every pivot is >= 1.
    """
    nz = out_row.shape[0]
    m = nz - 1
    b = 1.0 + 2.0 * r_imp
    if drained:
        cp[0] = 0.0
        # d[0] already holds the Dirichlet value
    else:
        cp[0] = -2.0 * r_imp / b
        d[0] = d[0] / b
    for k in range(1, m):
        piv = b + r_imp * cp[k - 1]  # b - a c'_{k-1} with a = -r_imp
        cp[k] = -r_imp / piv
        d[k] = (d[k] + r_imp * d[k - 1]) / piv
    out_row[m] = 0.0
    x = 0.0
    for k in range(m - 1, -1, -1):
        x = d[k] - cp[k] * x
        out_row[k] = x


@njit(cache=True, nogil=True)
def _column_step(
    p_row,
    hn_old,
    hn_new,
    por_old,
    por_new,
    c_v,
    E_m,
    rho_b_gn,
    rho_w_gn,
    drained,
    dt,
    scheme,
    fd_theta,
    cp,
    d,
    out_row,
):
    """One step of one node's column; ``cp``, ``d`` are scratch of length >= nz."""
    nz = p_row.shape[0]
    dz = 1.0 / (nz - 1)
    if hn_new < H_MIN:
        hn_pos = max(hn_new, 0.0)
        for k in range(nz):
            out_row[k] = -rho_w_gn * hn_pos * (1.0 - k * dz) if drained else 0.0
        return
    r = c_v * dt / (hn_new * hn_new * dz * dz)
    if scheme == FTCS:
        theta_i = 0.0
    elif scheme == THETA:
        theta_i = fd_theta
    elif r <= 0.5:
        theta_i = 0.0
    elif r * (1.0 - fd_theta) <= 0.5:
        theta_i = fd_theta
    else:
        theta_i = 1.0
    s_h = rho_b_gn * (hn_new - hn_old)
    s_n = 0.0
    if por_new != por_old:
        # exact step integral of -E_m/(1-n) dn/dt
        s_n = E_m * math.log1p(-(por_new - por_old) / (1.0 - por_old))
    p_base = -rho_w_gn * hn_new
    if scheme == FTCS and r > 0.5 * FTCS_MAX_SUB:
        theta_i = 1.0  # the column relaxes within the step: implicit Euler (L-stable)
    if scheme == FTCS and theta_i == 0.0 and r > 0.5:
        # FTCS sub-cycled inside its bound: m equal sub-steps of r / m <= 1/2, each with 1/m of
        # the step's sources (the thesis's explicit scheme at a stable step, section 4.8.1)
        m_sub = int(math.ceil(2.0 * r))
        r_sub = r / m_sub
        src = p_row
        for _ in range(m_sub):
            _explicit_rhs(src, r_sub, s_h / m_sub, s_n / m_sub, drained, p_base, dz, d)
            for k in range(nz - 1):
                out_row[k] = d[k]
            out_row[nz - 1] = 0.0
            src = out_row
        return
    _explicit_rhs(p_row, (1.0 - theta_i) * r, s_h, s_n, drained, p_base, dz, d)
    if theta_i == 0.0:
        for k in range(nz - 1):
            out_row[k] = d[k]
        out_row[nz - 1] = 0.0
    else:
        _thomas_into(theta_i * r, drained, cp, d, out_row)


@njit(cache=True, nogil=True, parallel=True)
def fd_step(
    p,
    hn_old,
    hn_new,
    por_old,
    por_new,
    c_v,
    E_m,
    rho_b_gn,
    rho_w_gn,
    drained,
    dt,
    scheme,
    fd_theta,
    out,
):
    """Advance every node's pore-pressure column by one step ``dt`` (thesis eq. 4.53, 5.2).

    Parameters
    ----------
    p : float64 (N, nz)
        Excess pore pressure ``Delta p_w`` (Pa) at the start of the step; ``p[:, 0]`` base,
        ``p[:, nz-1]`` surface. nz >= 2.
    hn_old, hn_new : float64 (N,)
        Normal column depth ``h`` (m) before and after the step; ``dh/dt = (hn_new - hn_old)/dt``.
        The diffusion coefficient uses ``hn_new``. Columns with ``hn_new < H_MIN`` are set to
        equilibrium.
    por_old, por_new : float64 (N,)
        Porosity ``n`` (-), 0 <= n < 1, before and after the step (third term of eq. 4.53).
    c_v : float64 (N,)
        Consolidation coefficient ``c_v = k_w E_m`` (m2/s), >= 0 (eq. 2.10, 3.196).
    E_m : float64 (N,)
        Oedometric modulus ``E_m`` (Pa), >= 0.
    rho_b_gn : float64 (N,)
        ``rho' g_n`` (Pa/m): buoyant (submerged) unit weight along the bed normal, the
        height-change source of eq. 4.53.
    rho_w_gn : float64 (N,)
        ``rho_w g_n`` (Pa/m): unit weight of the pore fluid; drained base value
        ``p[0] = -rho_w g_n h`` (eq. 5.2).
    drained : bool (N,)
        True over a permeable zone / drainage rack (Dirichlet base, eq. 5.2), False over
        impermeable terrain (zero flux base).
    dt : float
        Time step (s), >= 0.
    scheme : int
        ``FTCS`` (0), ``THETA`` (1) or ``AUTO`` (2); see the module docstring for the rule.
    fd_theta : float
        Implicitness in [0, 1] of the theta scheme (0.5 Crank-Nicolson, 1 implicit Euler);
        used by ``THETA`` as given and by ``AUTO`` inside its positivity bound.
    out : float64 (N, nz)
        Excess pore pressure at the end of the step (Pa), written. May be ``p`` itself.
    """
    if scheme < 0 or scheme > 2:
        raise ValueError("fd_step: scheme must be 0 (FTCS), 1 (THETA) or 2 (AUTO)")
    if not (fd_theta >= 0.0 and fd_theta <= 1.0):
        raise ValueError("fd_step: theta must lie in [0, 1]")
    nnode = p.shape[0]
    nz = p.shape[1]
    if nz < 2:
        raise ValueError("fd_step: nz must be >= 2")
    nchunks = (nnode + _CHUNK - 1) // _CHUNK
    for c in prange(nchunks):
        cp = np.empty(nz)
        d = np.empty(nz)
        i0 = c * _CHUNK
        i1 = min(i0 + _CHUNK, nnode)
        for i in range(i0, i1):
            _column_step(
                p[i],
                hn_old[i],
                hn_new[i],
                por_old[i],
                por_new[i],
                c_v[i],
                E_m[i],
                rho_b_gn[i],
                rho_w_gn[i],
                drained[i],
                dt,
                scheme,
                fd_theta,
                cp,
                d,
                out[i],
            )


@njit(cache=True, nogil=True, parallel=True)
def basal_excess(p, out):
    """Basal excess pore pressure ``Delta p_w^b = p[:, 0]`` (Pa) into ``out`` (N,).

    This is the value fed to the basal friction laws (``pb``, docs/model.md section 4).
    """
    for i in prange(p.shape[0]):
        out[i] = p[i, 0]


@njit(cache=True, nogil=True)
def basal(p):
    """Basal excess pore pressure ``p[:, 0]`` (Pa) as a new (N,) array."""
    out = np.empty(p.shape[0])
    basal_excess(p, out)
    return out


@njit(cache=True, nogil=True)
def ftcs_stable_dt(hn, c_v, nz):
    """Largest stable FTCS step (s): ``min_i h_i^2 dzeta^2 / (2 c_v,i)``.

    h (N,) depths (m), c_v (N,) consolidation coefficients (m2/s), nz points per column.
    Nodes with ``c_v <= 0`` or ``h < H_MIN`` (skipped by ``fd_step``) impose no bound;
    ``inf`` when none does.
    """
    dz = 1.0 / (nz - 1)
    best = np.inf
    for i in range(hn.shape[0]):
        if c_v[i] > 0.0 and hn[i] >= H_MIN:
            best = min(best, hn[i] * hn[i] * dz * dz / (2.0 * c_v[i]))
    return best


@njit(cache=True, nogil=True, parallel=True)
def init_profile(pb, nz, out):
    """Quarter-cosine column ``p(zeta) = pb cos(pi zeta / 2)`` (eq. 4.56-4.57) into ``out``.

    pb (N,) basal excess pore pressure (Pa); nz points; out (N, nz) written. The profile is
    zero at the surface (set exactly) and has zero gradient at the base.
    """
    dz = 1.0 / (nz - 1)
    for i in prange(pb.shape[0]):
        for k in range(nz - 1):
            out[i, k] = pb[i] * math.cos(0.5 * math.pi * k * dz)
        out[i, nz - 1] = 0.0


INIT_PROFILES = {"linear": 0, "cosine": 1, "uniform": 2}


@njit(cache=True, nogil=True)
def init_column(pb, nz, kind, out):
    """The initial excess pore pressure through the depth from its basal value ``pb``:
    ``kind`` 0 linear ``pb (1 - zeta)`` (the excess ``p_rel rho' g (h - z)`` of a mixture
    liquefied to the same p_rel at every depth, thesis Figure 5-12a), 1 the quarter cosine
    ``pb cos(pi zeta / 2)`` (eq. 4.56-4.57, the cosine model's own shape), 2 uniform ``pb``
    below a drained surface (Terzaghi's classical start). The surface value is 0 in all three."""
    if kind == 1:
        init_profile(pb, nz, out)
        return
    dz = 1.0 / (nz - 1)
    for i in range(pb.shape[0]):
        for k in range(nz - 1):
            out[i, k] = pb[i] * (1.0 - k * dz) if kind == 0 else pb[i]
        out[i, nz - 1] = 0.0

