"""Cell linked-list neighbour search against the O(N^2) oracle (engine/neighbours.py, thesis 4.8.5).

Property: for any particle set (1D with y = 0, or 2D; with duplicates / coincident points
and clusters), any cell size, and per-particle radii <= the cell size, ``list_pairs``
returns exactly the set of pairs of ``all_pairs`` (i < nq, j != i, |x_i - x_j| < r_i), and
``count_pairs`` gives, per query particle, the number of those pairs. Exact set equality;
no tolerance.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine import neighbours

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def particle_sets(draw):
    """(x (N, 2), cell size, radii (N,), nq, active) with duplicates and clusters."""
    dim = draw(st.sampled_from([1, 2]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(1, 120))
    size = draw(st.floats(0.01, 5.0))
    span = size * draw(st.floats(0.1, 30.0))
    layout = draw(st.sampled_from(["uniform", "clustered", "lattice", "coincident"]))
    if layout == "uniform":
        x = rng.uniform(-span, span, (n, 2))
    elif layout == "clustered":
        k = int(rng.integers(1, 5))
        centres = rng.uniform(-span, span, (k, 2))
        x = centres[rng.integers(0, k, n)] + rng.normal(0.0, 0.3 * size, (n, 2))
    elif layout == "lattice":
        # points exactly on cell-size multiples: distances equal to the radius, cell edges
        m = int(np.ceil(np.sqrt(n)))
        ij = np.stack(np.meshgrid(np.arange(m), np.arange(m)), -1).reshape(-1, 2)[:n]
        x = ij * size * draw(st.sampled_from([0.5, 1.0, 1.0 / 3.0]))
    else:
        x = np.repeat(rng.uniform(-span, span, (-(-n // 10), 2)), 10, axis=0)[:n]
    # duplicates: copy some points exactly
    ndup = draw(st.integers(0, n // 2))
    if ndup:
        x[rng.integers(0, n, ndup)] = x[rng.integers(0, n, ndup)]
    if dim == 1:
        x[:, 1] = 0.0
    x = np.ascontiguousarray(x, dtype=np.float64)
    radius_mode = draw(st.sampled_from(["equal", "random"]))
    if radius_mode == "equal":
        radii = np.full(n, size * draw(st.floats(0.05, 1.0)))
    else:
        radii = size * rng.uniform(0.0, 1.0, n)
    nq = draw(st.integers(1, n))
    return x, size, radii, nq


def _pairs_set(a: np.ndarray) -> set:
    return {(int(i), int(j)) for i, j in a}


_PROBE = textwrap.dedent("""
    import sys
    import numpy as np
    from engine import neighbours
    x = np.random.default_rng(0).uniform(-5, 5, (50, 2))
    r = np.full(50, 1.0)
    cl = neighbours.build(x, 1.0)
    if sys.argv[1] == "count":
        c = np.zeros(50, np.int64)
        neighbours.count_pairs(x, 50, r, *cl.unpack(), c)
    else:
        for _ in range(20):
            p = neighbours.list_pairs(x, 50, r, *cl.unpack())
    print("ok")
""")


def _probe(mode: str, env: dict | None = None) -> int:
    """Run the probe in a fresh interpreter; its return code (-11 = segmentation fault)."""
    e = dict(os.environ)
    if env:
        e.update(env)
    return subprocess.run([sys.executable, "-c", _PROBE, mode], env=e, capture_output=True,
                          timeout=300).returncode


@lru_cache(maxsize=1)
def _list_pairs_loads_safely() -> int:
    return _probe("list")


@pytest.fixture(autouse=True)
def _no_segfault_in_this_process(request):
    """Calling a crashing list_pairs in-process would kill the whole pytest session: probe it
    in a subprocess first and fail (not skip) with the reason."""
    if request.node.name == "test_list_pairs_survives_cached_load":
        return
    rc = _list_pairs_loads_safely()
    if rc != 0:
        pytest.fail(f"neighbours.list_pairs crashes in a fresh interpreter (return code {rc}) with "
                    "the current numba cache; see test_list_pairs_survives_cached_load")


@SETTINGS
@given(particle_sets())
def test_list_pairs_equals_all_pairs(data):
    """list_pairs == all_pairs as sets (exact), no duplicate pair in list_pairs, and
    count_pairs[i] == number of oracle pairs with first index i."""
    x, size, radii, nq = data
    active = np.ones(x.shape[0], np.bool_)
    cl = neighbours.build(x, size, active)
    assert cl.size >= size  # the cell never shrinks below the support radius
    got = neighbours.list_pairs(x, nq, radii, *cl.unpack())
    ref = neighbours.all_pairs(x, nq, radii, active)
    assert len(_pairs_set(got)) == got.shape[0], "list_pairs returned a pair twice"
    assert _pairs_set(got) == _pairs_set(ref)
    counts = np.zeros(nq, np.int64)
    neighbours.count_pairs(x, nq, radii, *cl.unpack(), counts)
    ref_counts = np.bincount(ref[:, 0], minlength=nq) if ref.shape[0] else np.zeros(nq, np.int64)
    np.testing.assert_array_equal(counts, ref_counts)


@SETTINGS
@given(particle_sets(), st.integers(0, 2**32 - 1))
def test_list_pairs_with_inactive_particles(data, seed):
    """With some particles inactive (not binned), the pairs of active query particles from
    list_pairs equal all_pairs (which skips inactive i and j) exactly, as sets."""
    x, size, radii, nq = data
    rng = np.random.default_rng(seed)
    active = rng.uniform(size=x.shape[0]) < 0.7
    cl = neighbours.build(x, size, active)
    got = neighbours.list_pairs(x, nq, radii, *cl.unpack())
    got = got[active[got[:, 0]]] if got.shape[0] else got
    ref = neighbours.all_pairs(x, nq, radii, active)
    assert _pairs_set(got) == _pairs_set(ref)


def test_coincident_points_are_neighbours():
    """Coincident points (distance 0 < r) are each other's neighbours, never themselves:
    3 copies of one point give the 6 ordered pairs (i, j), i != j."""
    x = np.zeros((3, 2))
    r = np.full(3, 0.5)
    cl = neighbours.build(x, 0.5)
    got = _pairs_set(neighbours.list_pairs(x, 3, r, *cl.unpack()))
    assert got == {(i, j) for i in range(3) for j in range(3) if i != j}


def test_pathological_spread_guard():
    """Two far-apart clusters (the cell count guard enlarges the cell): still exact."""
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(0, 0.01, (20, 2)), 1e6 + rng.normal(0, 0.01, (20, 2))])
    r = np.full(40, 0.02)
    cl = neighbours.build(x, 0.02)
    got = neighbours.list_pairs(x, 40, r, *cl.unpack())
    ref = neighbours.all_pairs(x, 40, r, np.ones(40, np.bool_))
    assert _pairs_set(got) == _pairs_set(ref)


def test_list_pairs_survives_cached_load(tmp_path):
    """Regression: list_pairs (serial, cache=True) calls count_pairs (parallel=True, cache=True).
    With an empty numba cache, compile count_pairs in one interpreter, then list_pairs in a
    second, then load list_pairs from the cache in a third: every run must exit 0 (numba
    0.68 segfaults, return code -11, in the third when list_pairs links a cached parallel
    count_pairs)."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba_cache")}
    rcs = [_probe(m, env) for m in ("count", "list", "list")]
    assert rcs == [0, 0, 0], f"return codes {rcs}"
