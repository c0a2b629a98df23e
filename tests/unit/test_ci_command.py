"""`.ci/run` calls exactly the README's test command, and that command type-checks with mypy
before pytest (README.md quick start, pyproject.toml [tool.mypy])."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_ci_runs_the_readme_command_with_mypy_before_pytest():
    readme = (ROOT / "README.md").read_text()
    cmds = re.findall(r"^ {4}(python3 -m pip install -q -e \"\.\[dev\]\" .*)$", readme, re.M)
    assert len(cmds) == 1, cmds
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln.startswith("python3 -m pip")]
    assert ci == cmds
    steps = [s.strip() for s in cmds[0].split("&&")]
    assert steps[1:] == ["python3 -m mypy", "python3 -m pytest -q"]
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert '"mypy>=1.10"' in pyproject and 'files = ["service", "worker"]' in pyproject
