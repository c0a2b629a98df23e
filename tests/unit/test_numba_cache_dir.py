"""Numba's kernel cache goes to a per-user folder (engine/__init__.py), each case in a fresh
interpreter: ``${XDG_CACHE_HOME}/runout/numba`` by default, ``$NUMBA_CACHE_DIR`` when set, a
temporary folder (with a warning) when neither can be written; never the package's folder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import json, os, sys, warnings
warnings.simplefilter("always")
if "numba" in sys.argv:
    import numba  # imported before the engine
import engine
from engine import kernels
import numba
assert kernels.support(0) == 2.0  # compiles a cache=True kernel and writes its cache files
print(json.dumps({"env": os.environ["NUMBA_CACHE_DIR"], "config": numba.config.CACHE_DIR,
                  "package": os.path.dirname(engine.__file__)}))
"""


def _probe(env_over: dict, *args: str) -> tuple[dict, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(env_over)
    p = subprocess.run([sys.executable, "-c", PROBE, *args], env=env, capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1]), p.stderr


def _cache_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.suffix in (".nbi", ".nbc")]


def test_default_is_xdg_cache_home(tmp_path):
    package = ROOT / "engine"
    before = {(p, p.stat().st_mtime_ns) for p in _cache_files(package)}  # left by older versions
    out, _ = _probe({"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    import engine

    want = tmp_path / "xdg" / "runout" / "numba" / engine.source_key()
    assert Path(out["env"]) == want and Path(out["config"]) == want
    files = _cache_files(want)
    assert any("kernels" in p.name for p in files), files
    after = {(p, p.stat().st_mtime_ns) for p in _cache_files(Path(out["package"]))}
    assert after <= before, f"cache files written into the package: {sorted(after - before)[:3]}"


def test_numba_cache_dir_is_honoured(tmp_path):
    given = tmp_path / "mine"
    out, _ = _probe({"NUMBA_CACHE_DIR": str(given), "XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert Path(out["env"]) == given and Path(out["config"]) == given
    assert _cache_files(given)
    assert not (tmp_path / "xdg").exists()


def test_numba_imported_first(tmp_path):
    out, _ = _probe({"XDG_CACHE_HOME": str(tmp_path / "xdg")}, "numba")
    import engine

    want = tmp_path / "xdg" / "runout" / "numba" / engine.source_key()
    assert Path(out["config"]) == want
    assert _cache_files(want)


def test_unwritable_falls_back_with_a_warning(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out, err = _probe({"XDG_CACHE_HOME": str(blocker)})
    assert "not writable" in err
    folder = Path(out["config"])
    assert not str(folder).startswith(str(blocker)) and folder.is_dir()
    assert _cache_files(folder)


def test_cache_folder_changes_with_the_sources(tmp_path):
    """A kernel's cache is checked against its own file only, so the default folder is keyed
    by a digest of all the engine's sources: editing any of them gives a new folder."""
    import shutil

    import engine

    copy = tmp_path / "engine"
    shutil.copytree(ROOT / "engine", copy, ignore=shutil.ignore_patterns("__pycache__"))
    key = engine.source_key(copy)
    assert key == engine.source_key(ROOT / "engine")
    f = copy / "law_params.py"
    f.write_text(f.read_text() + "\n# edited\n")
    assert engine.source_key(copy) != key
