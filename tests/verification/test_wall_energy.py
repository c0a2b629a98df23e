"""A wall makes no energy (engine/neighbours.py mirror ghosts, engine/sph.py enforce_walls;
thesis 4.9.3: the normal velocity into the wall is removed, the height normalized near it).

A frictionless layer (mu = 0, no pore pressure) slides down a 20 deg plane into a short wall
across its path, as short as or shorter than the node spacing (so most of the flow meets the
wall's ends, where the mirror images of a finite segment stop): no node is faster than a fall
from the top of the release through its whole vertical depth, V <= sqrt(2 g (dZ + H0)), and the
kinetic plus potential energy at the end is at most the start's potential energy plus the
layer's pressure head sum vol g H0 (the most the pressure can turn into motion). The terrain
is a plane (no curvature term), so what is tested is the wall alone. Measured (the same before
and after the curvature limit of engine/rhs.py, which does not act on a plane), wall length /
node spacing: 2.0 / 1.43 m: peak 20.1 against 22.2 m/s; 6.0 / 0.59 m: 21.0 against 23.0 m/s;
1.0 / 2.0 m: 19.5 against 21.7 m/s; the end's energy below the start's potential energy by 16,
33 and 45 % of the pressure head (the artificial viscosity at the impact).
"""

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.scene import build_scene

G = 9.81
SLOPE = 20.0
THICK = 2.0


def _energy(ter, x, v, vol):
    """sum vol (|V|^2 / 2 + g Z): the bed-parallel kinetic and the potential energy per density."""
    d = ter.sample(x)
    vz = v[:, 0] * d[:, 1] + v[:, 1] * d[:, 2]
    return float((vol * (0.5 * (v[:, 0] ** 2 + v[:, 1] ** 2 + vz ** 2) + G * d[:, 0])).sum())


@pytest.mark.parametrize("wall_length, particles", [(2.0, 50), (6.0, 300), (1.0, 30)])
def test_a_short_wall_makes_no_energy(wall_length, particles):
    d = {"scenario": {"end_time": 5.0, "output_interval": 0.25, "dimension": 2},
         "terrain": {"kind": "plane", "slope_deg": SLOPE, "length": 150.0, "cell": 1.0, "width": 60.0},
         "release": {"box": {"x": [20.0, 30.0], "y": [-5.0, 5.0], "thickness": THICK}, "solid_fraction": 1.0},
         "zones": {"walls": [{"from": [45.0, -wall_length / 2], "to": [45.0, wall_length / 2]}]},
         "model": {"phases": 1, "rheology": {"law": "frictional", "mu": 0.0}, "pore_pressure": {"model": "none"}},
         "numerics": {"stop_ke_fraction": 0.0, "fidelity": "screening", "particles": particles}}
    scn = load_scenario(d)
    x0 = api.prepare(scn, build_scene(scn, None))[2].x.copy()  # the start the run begins from
    scene, rec, res, _ = api.simulate_scenario(scn)
    P, ter = res.particles, scene.terrain
    assert res.volume_left_domain == 0.0, res.losses  # the plane is large enough: every node is counted
    h0 = THICK / math.cos(math.radians(SLOPE))
    z = ter.sample(x0)[:, 0]
    bound = math.sqrt(2.0 * G * (z.max() - ter.sample(P.x)[:, 0].min() + h0))
    vmax = max(r["max_speed"] for r in rec.rows)  # every 0.25 s
    assert vmax <= bound, (vmax, bound)
    e_end = _energy(ter, P.x, P.v, P.vol)
    e_start = float((P.vol * G * (z + h0)).sum())
    assert e_end <= e_start, (e_end, e_start)
    # the flow met the wall: some node ended downslope of it
    assert P.x[:, 0].max() > 45.0
