"""Ritter's dry-bed dam break, frictionless, 1D (docs/model.md sections 2 and 8-9).

Set-up: a reservoir of depth h0 = 1 m on x in [0, x0 = 10] m behind a dam at x0, a
horizontal bed of 30 m with end walls, frictionless (``frictional`` with mu = 1e-9), no
pore pressure, no curvature, solid fraction 1. Closed form (Ritter 1892), for t > 0 and
c0 = sqrt(g h0):

    h(x, t) = h0                              for x <= x0 - c0 t
            = (2 c0 - (x - x0)/t)^2 / (9 g)   for x0 - c0 t <= x <= x0 + 2 c0 t
            = 0                               beyond.

From it, the point where the depth equals h_f is ``x_f(h_f) = x0 + (2 c0 - 3 sqrt(g h_f)) t``
(tending to the dry front x0 + 2 c0 t as h_f -> 0), and the fluid ahead of a point at
distance s behind the dry front has volume per unit width ``s^3 / (27 g t^2)``, so the
parcel with volume m/2 ahead of it (the centre of a node of volume m) lies at
``x0 + 2 c0 t - (27 g m / 2)^(1/3) t^(2/3)``.

Errors are measured on the gridded depth of the last output (``rec.last["depth"]``, the SPH
interpolation on the terrain cells, cell = 0.01 m so the grid does not limit them) and on the
particles. Every test states its tolerance and asserts it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.api import simulate_scenario
from engine.config import load_scenario

G = 9.81
H0 = 1.0
X0 = 10.0
C0 = math.sqrt(G * H0)
T_END = 1.0


def ritter_scenario(spacing: float | None = None):
    num = {"stop_ke_fraction": 0.0}
    if spacing is not None:
        num["spacing"] = spacing
    return load_scenario({
        "scenario": {"name": "ritter", "end_time": T_END, "output_interval": T_END, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": 30.0, "cell": 0.01, "end_walls": True},
        "release": {"box": {"x": [0.0, X0], "thickness": H0}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "frictional", "mu": 1e-9}, "pore_pressure": {"model": "none"},
                  "curvature": False},
        "numerics": num,
        "report": {"runout_origin": [X0, 0.0]},
    })


def ritter_depth(x: np.ndarray, t: float) -> np.ndarray:
    """Closed-form depth h(x, t) of the dry-bed dam break."""
    xi = (x - X0) / t
    h = np.where(xi <= -C0, H0, (2 * C0 - xi) ** 2 / (9 * G))
    return np.where(xi >= 2 * C0, 0.0, h)


def depth_front(xs: np.ndarray, depth: np.ndarray, h_f: float) -> float:
    """Farthest x where the gridded depth >= h_f, interpolated linearly to the crossing."""
    k = int(np.nonzero(depth >= h_f)[0].max())
    x = xs[k]
    if k + 1 < depth.size and depth[k] > depth[k + 1]:
        x += (xs[k + 1] - xs[k]) * (depth[k] - h_f) / (depth[k] - depth[k + 1])
    return float(x)


class RitterRun:
    """One run and its measured errors."""

    def __init__(self, spacing: float | None):
        scn = ritter_scenario(spacing)
        scene, rec, res, _ = simulate_scenario(scn)
        self.spacing = scene.spacing
        self.t = rec.rows[-1]["t"]
        assert abs(self.t - T_END) < 1e-9
        self.xs = scene.terrain.cell_centres()[0]
        self.depth = rec.last["depth"][0]
        self.rec = rec
        P = res.particles
        act = P.active
        assert act.all()
        x = P.x[act, 0]
        i = int(np.argmax(x))
        self.node_x = float(x[i])
        self.node_m = float(P.vol[act][i])
        # closed-form position of the parcel with half the node's volume ahead of it
        self.parcel_x = X0 + 2 * C0 * self.t - (27 * G * self.node_m / 2) ** (1 / 3) * self.t ** (2 / 3)

    def front_at(self, h_f: float) -> tuple[float, float]:
        """(measured, closed-form) x of the depth-h_f front."""
        return depth_front(self.xs, self.depth, h_f), X0 + (2 * C0 - 3 * math.sqrt(G * h_f)) * self.t

    def front_error(self, h_f: float) -> float:
        """|x_meas - x_f(h_f)| relative to the distance x_f(h_f) - x0 travelled past the dam."""
        xm, xe = self.front_at(h_f)
        return abs(xm - xe) / (xe - X0)

    def node_front_error(self) -> float:
        """Lag of the farthest node behind its parcel, relative to the parcel's distance past x0."""
        return (self.parcel_x - self.node_x) / (self.parcel_x - X0)

    def l1_error(self) -> float:
        """sum |h - h_exact| / sum |h_exact| over the wave, x in [x0 - c0 t, end of the bed]
        (the dry bed ahead of the front is included so that any precursor counts)."""
        w = self.xs >= X0 - C0 * self.t
        he = ritter_depth(self.xs[w], self.t)
        return float(np.abs(self.depth[w] - he).sum() / np.abs(he).sum())


@pytest.fixture(scope="module")
def default_run():
    return RitterRun(None)


@pytest.fixture(scope="module")
def refinement():
    return [RitterRun(s) for s in (0.1, 0.05, 0.025)]


def test_front_at_default_fidelity(default_run):
    """At the default fidelity (standard: 200 nodes over the 10 m reservoir) the front of
    depth h_f = 0.01 h0 lies at x_f(h_f) = x0 + (2 c0 - 3 sqrt(g h_f)) t within 3 % of the
    distance travelled past the dam; the front of depth h_f = 1e-3 m lies within 5 % of the
    dry-front limit 2 c0 t = 6.264 m past the dam; and the front the Recorder reports
    (``report.front_threshold`` 0.01 m = 0.01 h0) agrees with the same closed form within 3 %."""
    r = default_run
    err = r.front_error(0.01 * H0)
    xm, xe = r.front_at(0.01 * H0)
    assert err < 0.03, f"h_f = 0.01 m front at {xm - X0:.4f} m past the dam, closed form {xe - X0:.4f} m ({err:.2%})"
    x3, _ = r.front_at(1e-3)
    lim = 2 * C0 * r.t
    assert abs((x3 - X0) - lim) / lim < 0.05, f"h_f = 1e-3 front {x3 - X0:.4f} m vs 2 c0 t = {lim:.4f} m"
    fd = r.rec.rows[-1]["front_distance"]
    assert abs(fd - (xe - X0)) / (xe - X0) < 0.03, f"Recorder front_distance {fd:.4f} m vs {xe - X0:.4f} m"


def test_depth_l1_at_default_fidelity(default_run):
    """At the default fidelity the L1 error of the gridded depth against Ritter's h(x, t) over
    the wave (x >= x0 - c0 t), normalized by the L1 norm of the exact depth there, is < 5 %."""
    e = default_run.l1_error()
    assert e < 0.05, f"L1 depth error {e:.3%}"


# Bound on the mean observed order over the two halvings. Measured (heun, lagged Shepard
# depth, Monaghan smoothing, cubic spline, engine at 4c5ce72): node-front errors 1.95 %,
# 1.42 %, 0.97 % (orders 0.46, 0.55) and L1 errors 1.58 %, 1.05 %, 0.83 % (orders 0.59, 0.34).
# The SPH dry-bed front converges sub-linearly (the kernel smears the wet/dry tip where the
# exact depth vanishes like (x_f - x)^2), so 0.35 (an error ratio of 1.27 per halving) is a
# meaningful floor that still catches a lost order (0 = no convergence).
MIN_MEAN_ORDER = 0.35


def _orders(e):
    return [math.log2(e[k] / e[k + 1]) for k in range(len(e) - 1)]


def test_node_front_converges(refinement):
    """At spacing 0.1, 0.05, 0.025 m the farthest node lags the closed-form parcel position
    x0 + 2 c0 t - (27 g m/2)^(1/3) t^(2/3) (m = its volume per unit width) by an error that
    decreases at each halving, with mean observed order log2(e_k/e_k+1) > MIN_MEAN_ORDER = 0.35."""
    e = [r.node_front_error() for r in refinement]
    assert all(v > 0 for v in e), f"node ahead of its parcel: {e}"
    assert e[0] > e[1] > e[2], f"node-front errors do not decrease: {e}"
    o = _orders(e)
    assert np.mean(o) > MIN_MEAN_ORDER, f"node-front errors {e}, orders {o}"


def test_depth_l1_converges(refinement):
    """At spacing 0.1, 0.05, 0.025 m the L1 depth error against Ritter's h(x, t) decreases at
    each halving, with mean observed order log2(e_k/e_k+1) > MIN_MEAN_ORDER = 0.35."""
    e = [r.l1_error() for r in refinement]
    assert e[0] > e[1] > e[2], f"L1 errors do not decrease: {e}"
    o = _orders(e)
    assert np.mean(o) > MIN_MEAN_ORDER, f"L1 errors {e}, orders {o}"


def test_depth_front_converges_to_closed_form(refinement):
    """At every spacing of the refinement the h_f = 0.01 m front lies within 3 % of
    x_f(h_f) = x0 + (2 c0 - 3 sqrt(g h_f)) t (distance past the dam)."""
    for r in refinement:
        assert r.front_error(0.01) < 0.03, (r.spacing, r.front_at(0.01))


def test_front_against_the_dry_bed_limit(default_run, refinement):
    """The issue's closed form itself: Ritter's front x0 + 2 sqrt(g h0) t = 6.264 m past the dam
    at 1 s, read as the farthest point where the gridded depth still reaches h_f = 1e-4 h0.
    At the default fidelity within 3 % (measured 1.55 %), and the error shrinks at each halving
    of the spacing (measured 3.17 %, 1.55 %, 0.53 % at 0.1, 0.05, 0.025 m)."""
    limit = 2 * C0 * T_END
    x, _ = default_run.front_at(1e-4 * H0)
    assert abs((x - X0) / limit - 1.0) < 0.03, x - X0
    errs = [abs((r.front_at(1e-4 * H0)[0] - X0) / limit - 1.0) for r in refinement]
    assert errs[0] > errs[1] > errs[2], errs
