"""The ``runout`` command: the engine's subcommands (``engine/cli.py``: run, validate, schema,
score, calibrate, warmup) and the service's (``service/cli.py``: serve, worker, beat), and
``calibrate --service URL``, which runs a calibration's members on a service's workers
(``service/client.py``). It sits above both packages, so that the engine never imports the
service; ``python -m engine.cli`` is the engine's commands alone."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from engine import cli as engine_cli
from engine.cli import _err
from engine.errors import RunoutError


def build_parser() -> argparse.ArgumentParser:
    from service.cli import add_subcommands

    p = argparse.ArgumentParser(prog="runout", description="Debris-flow runout: two-phase SPH with FD pore pressure.")
    sub = p.add_subparsers(dest="command", required=True)
    c = engine_cli.add_subcommands(sub)["calibrate"]
    c.add_argument("--service", metavar="URL", help="run the members on the service's workers at URL "
                   "(the API key from RUNOUT_API_KEY) instead of locally")
    c.set_defaults(func=lambda args: engine_cli.cmd_calibrate(args, remote=calibrate_on_service))
    add_subcommands(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def calibrate_on_service(args, base_raw: dict, path: Path, out: Path, n: int, t0: float) -> int:
    """``runout calibrate --service URL``: the members on the service's workers (service/client.py)."""
    import shutil
    import time

    from engine.calibrate import parse_vary
    from service.client import calibrate_remote

    def line(done, failed, total):
        if not args.quiet:
            rate = 60.0 * done / max(time.perf_counter() - t0, 1e-9)
            print(f"progress: calibration: {done} / {total} members done, {failed} failed, on {args.service}, "
                  f"{rate:.3g} members/min", file=sys.stderr, flush=True)

    try:
        st = calibrate_remote(args.service, base_raw, path.parent, [parse_vary(v) for v in args.vary], args.samples,
                              args.sampling, args.seed, args.score, out, line)
    except RunoutError as e:
        shutil.rmtree(out, ignore_errors=True)
        return _err(e)
    wall = time.perf_counter() - t0
    best = json.loads((out / "calibration.json").read_text()) if (out / "calibration.json").is_file() else {}
    from engine import calibrate

    res = {"best_member": best.get("member"), "parameters": best.get("parameters"), "objective": args.score,
           "scores": calibrate.flat_scores(best.get("scores") or {}), "members": n,
           "failed": st.get("members_failed"), "service": args.service, "calibration": st["id"], "wall_s": wall,
           "members_per_min": 60.0 * n / wall if wall > 0 else None, "out": str(out)}
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
