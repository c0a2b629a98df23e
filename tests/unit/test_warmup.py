"""The warm-up (engine/warmup.py): its scenarios run through the public API and reach the
model variants they name; ``runout warmup`` prints the seconds; a Celery pool process warms up
when it starts unless ``RUNOUT_WARMUP=0`` (worker/tasks.py)."""

from __future__ import annotations

import os

import pytest

from engine import api, cli, warmup
from engine.config import load_scenario
from runout import cli as runout_cli


def test_warm_up_scenarios_cover_the_variants():
    seen = {}
    for name, d in warmup.SCENARIOS.items():
        scene, rec, res, choice = api.simulate_scenario(load_scenario(d))
        assert scene.n <= 60 and res.n_steps > 0 and rec.n_frames >= 2, name
        seen[name] = (choice, res, rec, scene)
    c, res, _, _ = seen["1d-one-phase-cosine"]
    assert c["phases"] == 1 and c["pore_pressure"] == "cosine"
    c, res, _, _ = seen["1d-two-phase-fd-drag"]
    assert c["phases"] == 2 and c["pore_pressure"] == "fd" and res.particles.p is not None
    c, res, _, scene = seen["2d-one-phase-walls-voellmy-fd"]
    assert c["phases"] == 1 and c["pore_pressure"] == "fd" and len(scene.walls) > 0
    assert scene.drained is not None and scene.drained.any()
    _, _, rec, _ = seen["2d-entrainment"]
    assert rec.erosion is not None and rec.erosion.volume_eroded > 0


def test_warmup_and_cli(capsys):
    assert warmup.warm_up() > 0
    assert cli.main(["warmup", "--quiet"]) == 0
    assert float(capsys.readouterr().out.strip()) > 0


def test_worker_process_warms_up(monkeypatch):
    from worker import tasks
    from worker.app import celery_config
    from worker.settings import Settings, get_settings

    calls = []
    monkeypatch.setattr(warmup, "warm_up", lambda **k: calls.append(1) or 0.0)
    for value, n in (("1", 1), ("0", 0)):
        monkeypatch.setenv("RUNOUT_WARMUP", value)
        get_settings.cache_clear()
        # the worker's settings as a pool process would build them (RUNOUT_WARMUP read now)
        monkeypatch.setattr(tasks, "settings_of", lambda _app: Settings())
        calls.clear()
        tasks._warm_up()
        assert len(calls) == n
    get_settings.cache_clear()
    assert celery_config(Settings(warmup=True))["worker_proc_alive_timeout"] >= 600
    assert celery_config(Settings(warmup=False))["worker_proc_alive_timeout"] == 30.0


@pytest.mark.parametrize("flag,env", [([], None), (["--no-warmup"], "0")])
def test_runout_worker_switch(monkeypatch, flag, env):
    """``runout worker --no-warmup`` sets RUNOUT_WARMUP=0 before the settings are built."""
    from worker import app as app_mod
    from worker.settings import get_settings

    monkeypatch.setenv("RUNOUT_WARMUP", "1")
    monkeypatch.delenv("RUNOUT_WARMUP")  # restored (unset) at the end
    monkeypatch.setattr(app_mod.app, "worker_main", lambda argv: None)
    get_settings.cache_clear()
    try:
        args = runout_cli.build_parser().parse_args(["worker", *flag])
        assert args.func(args) == 0
        assert os.environ.get("RUNOUT_WARMUP") == env
        assert get_settings().warmup is (env is None)
    finally:
        get_settings.cache_clear()
