"""The gridding of nodes onto the DTM raster (issue 10 items 4 and 6; ``engine.gridding``).

A square sheet (4 x 4 m, 1 m thick, 64 nodes at 0.5 m) spreads for 8 s on a flat plane under
a weak Voellmy law (mu 0.02, xi 500) until it is a few centimetres thick and its nodes sit
farther apart than their capped smoothing lengths reach. Checked:

* the footprint at ``front_threshold`` (1 cm) is one patch with no isolated wet cell (a wet
  cell whose eight neighbours are dry) and no dry hole (a dry patch not connected to the
  raster's border); the same nodes gridded with their smoothing lengths alone leave holes,
  which is what the gridding rule is for;
* the raster holds the nodes' volume: ``sum_c h_c dx dy = sum_j M_j`` within 1 % (each node's
  kernel integrates to one, eq. 4.14; the 1 % is the cell quadrature of a kernel at least a
  cell wide);
* the footprint area changes by less than 5 % between the DTM's cell (0.5 m) and half of it,
  the nodes being the same (``numerics.spacing`` fixed, the plane exact at both cells);
* the peak rasters are maxima over every time step: one scene at output intervals of 4 s and
  0.25 s, both run to end_time, gives the same ``max_depth`` within 1 % and ``max_speed`` within 5 % of their largest
  value (the two runs' time steps differ, as each is cut at its output times), where the
  maxima over the output times alone differ by more than 20 %.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from engine import api
from engine.config import load_scenario
from engine.gridding import Gridder
from engine.outputs import CollectingSink

THRESHOLD = 0.01


def _sheet(output_interval=4.0, cell=0.5, stop=True):
    d = {"scenario": {"name": "sheet", "end_time": 8.0, "output_interval": output_interval, "dimension": 2},
         "terrain": {"kind": "plane", "slope_deg": 0.0, "length": 40.0, "width": 40.0, "cell": cell},
         "release": {"box": {"x": [18.0, 22.0], "y": [-2.0, 2.0], "thickness": 1.0}, "solid_fraction": 1.0},
         "model": {"rheology": {"law": "voellmy", "mu": 0.02, "xi": 500.0}, "pore_pressure": {"model": "none"}},
         "numerics": {"spacing": 0.5}, "report": {"front_threshold": THRESHOLD}}
    if not stop:
        d["numerics"]["stop_ke_fraction"] = 0.0
    sink = CollectingSink(profiles=False)
    scene, rec, res, _ = api.simulate_scenario(load_scenario(d), None, sink=sink)
    return scene, rec, res, sink


@pytest.fixture(scope="module")
def sheet():
    return _sheet()


def _defects(depth):
    """(isolated wet cells, dry cells in holes, wet patches) of the footprint depth >= THRESHOLD."""
    wet = depth >= THRESHOLD
    around = ndimage.convolve(wet.astype(int), np.ones((3, 3), int), mode="constant") - wet
    isolated = int((wet & (around == 0)).sum())
    lab, n = ndimage.label(~wet)
    border = set(np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])).tolist())
    holes = int(sum((lab == k).sum() for k in range(1, n + 1) if k not in border))
    return isolated, holes, ndimage.label(wet)[1]


def test_spreading_sheet_footprint_is_one_patch_without_holes(sheet):
    scene, rec, res, _ = sheet
    depth = rec.last["depth"]
    assert (depth >= THRESHOLD).sum() > 1000  # spread from 64 cells to a few thousand
    assert _defects(depth) == (0, 0, 1)
    # the same nodes gridded with their smoothing lengths alone: the rule is what closes the holes
    s = rec.last_snap
    act = s["active"] & (s["H"] > 0)
    plain = Gridder(scene.terrain, 2, 0, rec.kernel_scale, factor=0.0, floor=0.0)
    plain.accumulate(s["x"], s["vol"], s["hsm"], s["speed"], s["pb"], s["p_rel"], act, np.ones(act.size, bool))
    isolated, holes, _ = _defects(plain.fields()["depth"])
    assert holes + isolated > 0


def test_raster_holds_the_nodes_volume(sheet):
    scene, rec, res, _ = sheet
    ter = scene.terrain
    raster = rec.last["depth"].sum() * ter.dx * ter.dy  # flat plane: normal = vertical depth
    nodes = rec.last_snap["vol"][rec.last_snap["active"]].sum()
    assert raster == pytest.approx(nodes, rel=0.01)


def test_footprint_area_at_half_the_cell(sheet):
    scene, rec, res, _ = sheet
    scene2, rec2, res2, _ = _sheet(cell=0.25)
    # the same nodes (the spacing is fixed, the plane is exact at both cells)
    np.testing.assert_allclose(rec2.last_snap["x"], rec.last_snap["x"], atol=1e-9)
    area = (rec.last["depth"] >= THRESHOLD).sum() * scene.terrain.dx ** 2
    area2 = (rec2.last["depth"] >= THRESHOLD).sum() * scene2.terrain.dx ** 2
    assert abs(area2 - area) / area < 0.05, (area, area2)


def test_peak_rasters_do_not_depend_on_the_output_interval():
    # both to end_time: the stop rules are checked at output times, so with them the two runs
    # would end at different times (6.5 s and 8 s) and differ by the steps between
    _, a, _, sink_a = _sheet(stop=False)
    _, b, _, sink_b = _sheet(output_interval=0.25, stop=False)
    assert len(sink_b.frames) > 4 * len(sink_a.frames)
    assert np.abs(a.max_depth - b.max_depth).max() <= 0.01 * b.max_depth.max()
    assert np.abs(a.max_speed - b.max_speed).max() <= 0.05 * b.max_speed.max()
    # over the output times alone the two would differ: the per-step update is what matters
    at_outputs = [np.max([f[k] for f in s.frames], axis=0) for s in (sink_a, sink_b) for k in ("depth", "speed")]
    dA, vA, dB, vB = at_outputs
    assert np.abs(dA - dB).max() > 0.2 * dB.max()
    assert np.abs(vA - vB).max() > 0.2 * vB.max()


def _stretched_two_phase_sheet():
    """Two coincident node sets (solid, ``pore`` set, and fluid: where a two-phase release
    starts them) on a lattice stretched 4:1 along x (4 m x 1 m: a sheet drawn out down a
    channel), closed at its two y ends by rows at 1 m along x, on a flat 0.5 m grid."""
    from engine.terrain import Terrain

    ter = Terrain(np.zeros((60, 80)), 0.0, 0.0, 0.5, 0.5)
    pts = [(6.0 + 4.0 * i, 6.0 + 1.0 * j) for i in range(9) for j in range(17)]
    pts += [(xx, yy) for xx in np.arange(6.0, 38.0 + 1e-9, 1.0) for yy in (5.0, 23.0)]
    one = np.array(pts)
    n = one.shape[0]
    return ter, np.vstack([one, one]), np.r_[np.ones(n, bool), np.zeros(n, bool)]


def test_two_phase_sheet_has_no_enclosed_dry_cells():
    """The gridding length's node spacing d_j is counted among a node's own phase
    (engine/gridding.py): the stretched two-phase sheet of ``_stretched_two_phase_sheet`` grids
    without a dry cell enclosed by wet ones at 5, 10 and 20 % of its peak depth, as the same sheet
    as one node set does. Counted over both phases together, a node's coincident partner and its
    y-neighbours' partners put its 3rd nearest node at the 1 m spacing instead of the 4 m one and
    232 / 232 / 712 enclosed dry cells were left between the node columns (the 2D open Trondheim
    flume's two-phase deposit, trondheim_flume_none.toml: 6 enclosed in 5022 wet cells at its
    2 mm threshold, 0 in 5152 with the rule)."""
    ter, x, pore = _stretched_two_phase_sheet()
    n = x.shape[0]
    vol, hsm, act, zero = np.full(n, 0.5), np.full(n, 0.4), np.ones(n, bool), np.zeros(n)
    for label, xs, vols, pores in (("two phases", x, vol, pore),
                                   ("one phase", x[pore], 2.0 * vol[pore], np.ones(n // 2, bool))):
        g = Gridder(ter, 2, 0, 1.0, 1.3)
        g.accumulate(xs, vols, hsm[:xs.shape[0]], zero[:xs.shape[0]], zero[:xs.shape[0]], zero[:xs.shape[0]],
                     act[:xs.shape[0]], pores)
        depth = g.fields()["depth"]
        for frac in (0.05, 0.1, 0.2):
            wet = depth >= frac * depth.max()
            holes = int((ndimage.binary_fill_holes(wet) & ~wet).sum())
            assert holes == 0, f"{label}: {holes} enclosed dry cells at {frac:.0%} of the peak depth"
            assert wet.sum() > 2000
