"""Bed entrainment rates: the Numba kernels (thesis section 2.4, eq. 2.115-2.120).

Every erosion law shares one signature::

    e_R = erosion(hn, speed, tan_theta, params) -> float   # erosion rate, m/s, >= 0

* ``hn``         flow depth normal to the bed (m), > 0
* ``speed``      depth-averaged speed (m/s), >= 0
* ``tan_theta``  tangent of the bed slope along the flow, positive downhill; the slope laws
                 (Egashira, Blanc) give 0 for a flat or adverse bed
* ``params``     float64 array: ``params[0] = rho_s`` (grain density, kg/m3),
                 ``params[1] = rho_w`` (fluid density, kg/m3), ``params[2] = g`` (m/s2),
                 ``params[3:]`` the law's own parameters in the order of its ``Params`` model.

``e_R = -dZ/dt`` is positive when the bed is lowered (eq. 2.115); the node's volume grows by
``e_R vol / hn`` (eq. 4.50) and the entrained mass joins at rest. Where there is no erodible
layer left the solver does not call the law. The laws and their parameter
models are the table ``engine.law_params.EROSION``; ``EROSION_LAWS`` binds each to its kernel
and ``law_id`` selects the branch of the Numba dispatcher ``erosion_rate``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine.law_params import EROSION

# Index of the first law-specific parameter in the params array.
E0 = EROSION.first


# --------------------------------------------------------------------------- none


@njit(cache=True, nogil=True, fastmath=False)
def erosion_none(hn, speed, tan_theta, params):
    return 0.0


# --------------------------------------------------------------------------- hungr


def hungr_Es(V0: float, Vf: float, l: float) -> float:
    """Growth rate ``E_s = ln(V_f / V_0) / l`` (1/m) of eq. 2.117 from the volume entering
    (V0, m3) and leaving (Vf >= V0, m3) an erosion zone of path length l (m)."""
    if not (V0 > 0.0 and Vf >= V0 and l > 0.0):
        raise ValueError("hungr_Es needs V0 > 0, Vf >= V0 and l > 0")
    return math.log(Vf / V0) / l


@njit(cache=True, nogil=True, fastmath=False)
def erosion_hungr(hn, speed, tan_theta, params):
    return params[E0] * hn * speed


# --------------------------------------------------------------------------- egashira


@njit(cache=True, nogil=True, fastmath=False)
def egashira_tan_theta_e(params):
    """``tan(theta_e)`` of eq. 2.119."""
    buoy = (params[0] - params[1]) * params[E0 + 2]
    return buoy / (buoy + params[1]) * params[E0 + 3]


@njit(cache=True, nogil=True, fastmath=False)
def erosion_egashira(hn, speed, tan_theta, params):
    te = egashira_tan_theta_e(params)
    if not tan_theta > te:
        return 0.0
    # tan(theta - theta_e) = (tan theta - tan theta_e) / (1 + tan theta tan theta_e)
    return params[E0] * params[E0 + 1] * speed * (tan_theta - te) / (1.0 + tan_theta * te)


# --------------------------------------------------------------------------- blanc


@njit(cache=True, nogil=True, fastmath=False)
def erosion_blanc(hn, speed, tan_theta, params):
    if not tan_theta > 0.0:
        return 0.0
    return params[E0] * hn * speed * tan_theta**2.5


# --------------------------------------------------------------------------- registry
EROSION_LAWS = EROSION.bind({
    "none": erosion_none,
    "hungr": erosion_hungr,
    "egashira": erosion_egashira,
    "blanc": erosion_blanc,
})
_ID = EROSION.ids
NO_EROSION = _ID["none"]
HUNGR = _ID["hungr"]
EGASHIRA = _ID["egashira"]
BLANC = _ID["blanc"]


@njit(cache=True, nogil=True)
def erosion_rate(law_id, hn, speed, tan_theta, params):
    """Dispatch by ``law_id`` (the ids of ``engine.law_params.EROSION``): the erosion rate e_R (m/s)."""
    if law_id == NO_EROSION:
        return erosion_none(hn, speed, tan_theta, params)
    elif law_id == HUNGR:
        return erosion_hungr(hn, speed, tan_theta, params)
    elif law_id == EGASHIRA:
        return erosion_egashira(hn, speed, tan_theta, params)
    elif law_id == BLANC:
        return erosion_blanc(hn, speed, tan_theta, params)
    return np.nan
