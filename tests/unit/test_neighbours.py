"""Verlet neighbour lists against the O(N^2) oracle (engine/neighbours.py, thesis 4.8.5).

Property: for any node set (1D with y = 0, or 2D; with duplicates, coincident points and
clusters), any smoothing lengths and skin, the list of node i holds exactly the nodes
j != i with |x_i - x_j| < sup (h_i + h_j) / 2 + skin (exact set equality, no tolerance).
A list kept over moves must never miss a pair inside the support: either it is still valid
and holds every such pair, or ``ensure`` rebuilds it (a node moved farther than the skin
allows is caught, never silent).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine import neighbours
from engine.neighbours import VerletList

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SUP = 2.0


@st.composite
def node_sets(draw):
    """(x (N, 2), hsm (N,), active (N,)) with duplicates, clusters and lattices."""
    dim = draw(st.sampled_from([1, 2]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, 120))
    h = draw(st.floats(0.01, 2.0))
    span = h * draw(st.floats(0.1, 30.0))
    layout = draw(st.sampled_from(["uniform", "clustered", "lattice", "coincident"]))
    if layout == "uniform":
        x = rng.uniform(-span, span, (n, 2))
    elif layout == "clustered":
        k = int(rng.integers(1, 5))
        x = rng.uniform(-span, span, (k, 2))[rng.integers(0, k, n)] + rng.normal(0.0, 0.3 * h, (n, 2))
    elif layout == "lattice":
        m = int(np.ceil(np.sqrt(n)))
        ij = np.stack(np.meshgrid(np.arange(m), np.arange(m)), -1).reshape(-1, 2)[:n]
        x = ij * h * draw(st.sampled_from([0.5, 1.0, 1.0 / 3.0]))
    else:
        x = np.repeat(rng.uniform(-span, span, (-(-n // 10), 2)), 10, axis=0)[:n]
    ndup = draw(st.integers(0, n // 2))
    if ndup:
        x[rng.integers(0, n, ndup)] = x[rng.integers(0, n, ndup)]
    if dim == 1:
        x[:, 1] = 0.0
    if draw(st.booleans()):
        hsm = np.full(n, h)
    else:
        hsm = h * rng.uniform(0.2, 3.0, n)  # variable smoothing lengths, up to 15x apart
    active = rng.uniform(size=n) > draw(st.sampled_from([0.0, 0.3]))
    return np.ascontiguousarray(x, dtype=np.float64), hsm, active


def _oracle(x, hsm, active, skin):
    n = x.shape[0]
    out = set()
    for i in range(n):
        if not active[i]:
            continue
        for j in range(n):
            if j == i or not active[j]:
                continue
            r = np.hypot(*(x[i] - x[j]))
            if r < SUP * 0.5 * (hsm[i] + hsm[j]) + skin:
                out.add((i, j))
    return out


def _listed(nl):
    return {(i, int(j)) for i in range(nl.n) for j in nl.nbr[nl.off[i]:nl.off[i + 1]]}


@SETTINGS
@given(node_sets(), st.sampled_from([0.0, 0.1, 0.5]))
def test_verlet_list_equals_all_pairs(data, skin_factor):
    x, hsm, active = data
    nl = VerletList(SUP, skin_factor, np.zeros((0, 4)))
    nl.rebuild(x, np.zeros_like(x), hsm, active)
    assert _listed(nl) == _oracle(x, hsm, active, nl.skin)


@SETTINGS
@given(node_sets(), st.floats(0.0, 3.0), st.integers(0, 2**32 - 1))
def test_kept_list_never_misses_a_pair(data, move, seed):
    """Random moves of up to ``move`` x the skin and growth of h: after ``ensure`` every pair
    inside the support at the new positions is in the list (rebuilt or not)."""
    x, hsm, active = data
    rng = np.random.default_rng(seed)
    nl = VerletList(SUP, 0.2, np.zeros((0, 4)))
    nl.rebuild(x, np.zeros_like(x), hsm, active)
    x2 = x + rng.uniform(-1, 1, x.shape) * move * nl.skin
    if np.all(x[:, 1] == 0.0):
        x2[:, 1] = 0.0
    h2 = hsm * rng.uniform(1.0, 1.0 + 0.1 * move, hsm.shape)
    nl.ensure(x2, np.zeros_like(x2), h2, active)
    need = _oracle(x2, h2, active, 0.0)
    assert need <= _listed(nl)


def test_a_node_moved_past_the_skin_forces_a_rebuild():
    """One node of a lattice moved by more than half the skin: ``valid`` turns False and
    ``ensure`` rebuilds (n_builds counts it); a small uniform shift of all nodes keeps the
    list (the mean displacement is subtracted where there are no walls)."""
    m = 10
    ij = np.stack(np.meshgrid(np.arange(m), np.arange(m)), -1).reshape(-1, 2).astype(float)
    x = np.ascontiguousarray(ij)
    h = np.full(x.shape[0], 1.3)
    act = np.ones(x.shape[0], np.bool_)
    nl = VerletList(SUP, 0.2, np.zeros((0, 4)))
    nl.rebuild(x, np.zeros_like(x), h, act)
    assert nl.n_builds == 1
    shifted = x + np.array([3.0, -2.0])  # a whole-body move changes no neighbour
    assert nl.valid(shifted, h, act)
    assert not nl.ensure(shifted, np.zeros_like(x), h, act) and nl.n_builds == 1
    y = x.copy()
    y[55, 0] += 0.6 * nl.skin
    assert not nl.valid(y, h, act)
    assert nl.ensure(y, np.zeros_like(y), h, act) and nl.n_builds == 2
    assert _listed(nl) == _oracle(y, h, act, nl.skin)


def test_wall_ghosts_are_listed():
    """A node near a wall has its mirror ghost (index >= n) in the lists of its neighbours
    and in its own, within the support plus skin; ghosts carry the wall's mirror position."""
    x = np.array([[0.2, 0.0], [1.15, 0.0], [5.0, 0.0]])
    h = np.full(3, 0.5)
    act = np.ones(3, np.bool_)
    walls = np.array([[0.0, -10.0, 0.0, 10.0]])  # the line x = 0
    nl = VerletList(SUP, 0.1, walls)
    nl.rebuild(x, np.zeros_like(x), h, act)
    assert list(nl.src) == [0]  # only node 0 lies within sup h + skin of the wall
    assert np.allclose(nl.x_ext[3], [-0.2, 0.0])
    pairs = _listed(nl)
    assert (0, 3) in pairs and (1, 3) not in pairs  # |1.15 - (-0.2)| = 1.35 > 1.0 + skin 0.1
    assert (0, 1) in pairs and (2, 1) not in pairs


def test_all_pairs_oracle_on_coincident_points():
    x = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    r = np.full(3, 0.5)
    got = {(int(i), int(j)) for i, j in neighbours.all_pairs(x, 3, r, np.ones(3, np.bool_))}
    assert got == {(0, 1), (1, 0)}
