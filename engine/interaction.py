"""Drag between the solid and fluid phases: the Numba kernels (thesis eq. 3.170-3.176).

Every drag law shares one signature::

    C = drag(por, params) -> float   # drag coefficient, kg/m3/s

* ``por``     porosity n (-), 0 < n < 1 (outside it the laws raise ``ValueError``; where one
              phase is absent there is nothing to drag: skip the call, ``relax_pair`` copes)
* ``params``  float64 array: ``params[0] = rho_s`` (grain density, kg/m3), ``params[1] = rho_w``
              (fluid density, kg/m3), ``params[2] = g`` (m/s2), ``params[3:]`` the law's own
              parameters in the order of its ``Params`` model.

The interaction force per unit volume is ``R = C (v_w - v_s)``; per unit area it acts on the
solid as ``+R h`` and on the fluid as ``-R h``, so the mixture momentum is unchanged. The drag
is stiff at low permeability (V_T of 1e-4 m/s and below): the time loop applies it pairwise
and exactly over a step (``twophase.drag_*`` in ``substeps.Drag``); ``relax_pair`` is the
closed form for one solid-fluid pair that the tests check that exchange against. The laws and their parameter models are the table
``engine.law_params.DRAG``; ``DRAG_LAWS`` binds each to its kernel and ``law_id`` selects the
branch of the Numba dispatcher ``drag_coeff``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine.law_params import DRAG

# Index of the first law-specific parameter in the params array.
Q0 = DRAG.first


@njit(cache=True, nogil=True)
def _check_porosity(por):
    if not (0.0 < por < 1.0):
        raise ValueError("porosity n must be in (0, 1)")


# --------------------------------------------------------------------------- darcy


@njit(cache=True, nogil=True, fastmath=False)
def drag_darcy(por, params):
    _check_porosity(por)
    K = params[Q0]
    if not K > 0.0:
        raise ValueError("darcy: K must be > 0")
    return por * por * params[1] * params[2] / K


# --------------------------------------------------------------------------- anderson-jackson


@njit(cache=True, nogil=True, fastmath=False)
def drag_anderson_jackson(por, params):
    _check_porosity(por)
    v_t = params[Q0]
    if not v_t > 0.0:
        raise ValueError("anderson_jackson: V_T must be > 0")
    return por * (1.0 - por) / (v_t * por ** params[Q0 + 1]) * (params[0] - params[1]) * params[2]


# --------------------------------------------------------------------------- kozeny-carman


@njit(cache=True, nogil=True, fastmath=False)
def drag_kozeny_carman(por, params):
    _check_porosity(por)
    K0 = params[Q0]
    if not K0 > 0.0:
        raise ValueError("kozeny_carman: K0 must be > 0")
    shape = (1.0 - por) * (1.0 - por) if params[Q0 + 1] != 0.0 else 1.0 - por * por
    return shape / por * params[1] * params[2] / K0


# --------------------------------------------------------------------------- registry
DRAG_LAWS = DRAG.bind({
    "darcy": drag_darcy,
    "anderson_jackson": drag_anderson_jackson,
    "kozeny_carman": drag_kozeny_carman,
})
_ID = DRAG.ids
DARCY = _ID["darcy"]
ANDERSON_JACKSON = _ID["anderson_jackson"]
KOZENY_CARMAN = _ID["kozeny_carman"]


@njit(cache=True, nogil=True)
def drag_coeff(law_id, por, params):
    """Dispatch by ``law_id`` (the ids of ``engine.law_params.DRAG``): the drag coefficient C (kg/m3/s)."""
    if law_id == DARCY:
        return drag_darcy(por, params)
    elif law_id == ANDERSON_JACKSON:
        return drag_anderson_jackson(por, params)
    elif law_id == KOZENY_CARMAN:
        return drag_kozeny_carman(por, params)
    return np.nan


@njit(cache=True, nogil=True)
def equivalent_K(por, V_T, m, rho_s, rho_w):
    """Hydraulic conductivity (m/s) for which Darcy equals Anderson-Jackson (docs/model.md section 5):
    ``K = n^(m+1) V_T rho_w / ((1-n)(rho_s - rho_w))``."""
    _check_porosity(por)
    if not V_T > 0.0:
        raise ValueError("V_T must be > 0")
    if not rho_s > rho_w:
        raise ValueError("rho_s must be greater than rho_w")
    return por ** (m + 1.0) * V_T * rho_w / ((1.0 - por) * (rho_s - rho_w))


# --------------------------------------------------------------------------- stiff-safe update
@njit(cache=True, nogil=True)
def relax_rate(m_s, m_w, C_vol, hn_mix=1.0):
    """``1/tau = C h (1/m_s + 1/m_w)`` (1/s), the decay rate of ``v_w - v_s`` under the drag.

    With masses per unit area ``m_s = (1-n) rho_s h``, ``m_w = n rho_w h`` this is
    ``C (1/((1-n) rho_s) + 1/(n rho_w))``; with the default ``hn_mix = 1`` pass the partial
    densities ``(1-n) rho_s`` and ``n rho_w`` (per unit volume) instead."""
    return C_vol * hn_mix * (1.0 / m_s + 1.0 / m_w)


@njit(cache=True, nogil=True)
def relax_pair(v_s, v_w, m_s, m_w, C_vol, dt, hn_mix=1.0):
    """Apply the drag exactly over ``dt`` to one velocity component of a solid-fluid pair.

    ``m_s dv_s/dt = C h (v_w - v_s) = -m_w dv_w/dt``: the relative velocity decays as
    ``exp(-dt/tau)`` (``relax_rate``) and ``m_s v_s + m_w v_w`` is conserved, for any dt and any
    stiffness (unconditionally stable; the relative velocity never changes sign). ``m_s, m_w``
    are masses per unit area (kg/m2) with ``hn_mix`` the mixture depth (m), or partial densities
    (kg/m3) with the default ``hn_mix = 1``. A massless phase takes the other's velocity.
    Returns ``(v_s, v_w)`` after the step."""
    if m_s <= 0.0 and m_w <= 0.0:
        return v_s, v_w
    if m_s <= 0.0:
        return v_w, v_w
    if m_w <= 0.0:
        return v_s, v_s
    mass = m_s + m_w
    decay = math.exp(-dt * relax_rate(m_s, m_w, C_vol, hn_mix))
    v_mix = (m_s * v_s + m_w * v_w) / mass
    w = (v_w - v_s) * decay
    return v_mix - (m_w / mass) * w, v_mix + (m_s / mass) * w


@njit(cache=True, nogil=True)
def relax_pair_2d(v_s, v_w, m_s, m_w, C_vol, dt, hn_mix=1.0):
    """``relax_pair`` for velocity vectors (arrays of shape (2,), or any length), in place:
    ``v_s`` and ``v_w`` are overwritten with their values after the step."""
    if m_s <= 0.0 and m_w <= 0.0:
        return
    for k in range(v_s.shape[0]):
        a, b = relax_pair(v_s[k], v_w[k], m_s, m_w, C_vol, dt, hn_mix)
        v_s[k] = a
        v_w[k] = b
