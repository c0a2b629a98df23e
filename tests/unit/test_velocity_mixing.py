"""Velocity mixing (``numerics.velocity_mixing``, engine.sph.mix_velocities): the implicit
relaxation of each node's velocity toward the kernel-weighted mean of its neighbours',

    vbar_i = sum_j A_j W_ij v_j / sum_j A_j W_ij,  f_i = c |vbar_i - v_i| dt / sqrt(A_i),
    v_i <- (v_i + f_i vbar_i) / (1 + f_i),

checked against that formula summed here by brute force; a uniform velocity is left alone,
a node never passes its neighbourhood's mean, the other phase and wall ghosts are not
mixed, and the default (0) adds no sub-step, so no existing result changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine import sph
from engine.api import prepare
from engine.config import load_scenario
from engine.errors import ScenarioError
from engine.kernels import KERNELS, SUPPORT, W
from engine.rhs import model_for
from engine.scene import build_scene
from engine.substeps import VelocityMixing, pipeline

K = KERNELS["cubic"]


def all_pairs(n, ghosts=0):
    """A Verlet list holding every other node (and ``ghosts`` indices past the real ones)."""
    nbr = [[j for j in range(n + ghosts) if j != i] for i in range(n)]
    off = np.zeros(n + 1, np.int64)
    off[1:] = np.cumsum([len(r) for r in nbr])
    return off, np.array([j for r in nbr for j in r], np.int64)


def cloud(n=40, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 4.0, (n, 2))
    v = rng.normal(0.0, 1.0, (n, 2)) + np.array([5.0, 0.0])
    M = rng.uniform(0.5, 1.5, n)
    H = rng.uniform(0.5, 1.5, n)
    hsm = rng.uniform(0.8, 1.2, n)
    return x, v, M, H, hsm


def brute(x, v, M, H, hsm, phase, c, dt, dim=2):
    out = v.copy()
    sup = SUPPORT[K]
    for i in range(x.shape[0]):
        sw, s = 0.0, np.zeros(2)
        for j in range(x.shape[0]):
            if phase[j] != phase[i]:
                continue
            r = float(np.hypot(*(x[i] - x[j])))
            h = 0.5 * (hsm[i] + hsm[j])
            if r < sup * h:
                w = M[j] / H[j] * W(K, r, h, dim)
                sw += w
                s += w * v[j]
        vbar = s / sw
        f = c * float(np.hypot(*(vbar - v[i]))) * dt / math.sqrt(M[i] / H[i])
        out[i] = (v[i] + f * vbar) / (1.0 + f)
    return out


def mixed(x, v, M, H, hsm, phase, c, dt, ghosts=0):
    n = x.shape[0]
    off, nbr = all_pairs(n, ghosts)
    out = np.empty_like(v)
    sph.mix_velocities(x, v, M, H, hsm, np.ones(n, np.bool_), phase, n, K, 2, c, dt, off, nbr, out)
    return out


@pytest.mark.parametrize("c, dt", [(1.0, 0.01), (100.0, 0.1), (1.0e3, 1.0)])
def test_matches_the_formula(c, dt):
    x, v, M, H, hsm = cloud()
    phase = np.zeros(x.shape[0], np.int8)
    assert np.allclose(mixed(x, v, M, H, hsm, phase, c, dt), brute(x, v, M, H, hsm, phase, c, dt),
                       rtol=0, atol=1e-10)


def test_uniform_velocity_unchanged_and_zero_is_identity():
    x, v, M, H, hsm = cloud()
    phase = np.zeros(x.shape[0], np.int8)
    u = np.tile([3.0, -1.0], (x.shape[0], 1))
    assert np.allclose(mixed(x, u, M, H, hsm, phase, 100.0, 0.1), u, rtol=0, atol=1e-12)
    assert np.array_equal(mixed(x, v, M, H, hsm, phase, 0.0, 0.1), v)


def test_never_past_the_mean():
    """Each new velocity lies on the segment from v_i to vbar_i, however large c dt."""
    x, v, M, H, hsm = cloud(seed=3)
    phase = np.zeros(x.shape[0], np.int8)
    lo = mixed(x, v, M, H, hsm, phase, 1.0e-6, 1.0)  # ~v
    hi = mixed(x, v, M, H, hsm, phase, 1.0e9, 1.0)  # ~vbar
    out = mixed(x, v, M, H, hsm, phase, 100.0, 0.05)
    d_all = np.linalg.norm(hi - v, axis=1)
    assert np.all(np.linalg.norm(lo - v, axis=1) < 1e-4 * (1 + d_all))
    # collinear with (vbar - v) and a fraction in [0, 1] of it
    t = np.einsum("ij,ij->i", out - v, hi - v) / np.maximum(d_all ** 2, 1e-300)
    assert np.all((t >= -1e-9) & (t <= 1 + 1e-9))
    assert np.allclose(v + t[:, None] * (hi - v), out, atol=1e-6)
    assert np.all(np.linalg.norm(out - hi, axis=1) <= np.linalg.norm(v - hi, axis=1) + 1e-12)


def test_phases_and_ghosts_are_not_mixed():
    x, v, M, H, hsm = cloud()
    n = x.shape[0]
    phase = (np.arange(n) % 2).astype(np.int8)
    out = mixed(x, v, M, H, hsm, phase, 100.0, 0.1, ghosts=5)  # ghost indices >= n are skipped
    assert np.allclose(out, brute(x, v, M, H, hsm, phase, 100.0, 0.1), rtol=0, atol=1e-10)


def _scene(numerics):
    scn = load_scenario({
        "scenario": {"end_time": 1.0},
        "terrain": {"kind": "plane", "slope_deg": 20.0, "length": 60.0, "width": 20.0, "cell": 1.0},
        "release": {"box": {"x": [5.0, 15.0], "y": [-4.0, 4.0], "thickness": 1.0}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0}, "pore_pressure": {"model": "none"}},
        "numerics": numerics,
    })
    scene = build_scene(scn, None)
    phys, num, P, _ = prepare(scn, scene)
    model = model_for(P, scene.terrain, scene.walls, phys, num)
    model.prepare(P, 2)
    return scn, pipeline(model, P, phys, num, scene.terrain, scene.walls)


def test_default_adds_no_substep():
    scn, steps = _scene({})
    assert scn.numerics.velocity_mixing == 0.0
    assert not any(isinstance(s, VelocityMixing) for s in steps)
    _, steps = _scene({"velocity_mixing": 100.0})
    assert sum(isinstance(s, VelocityMixing) for s in steps) == 1


def test_negative_refused():
    with pytest.raises(ScenarioError) as e:
        _scene({"velocity_mixing": -1.0})
    assert e.value.field == "numerics.velocity_mixing"
