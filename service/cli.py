"""``runout serve | worker | beat``: the service's subcommands, registered by ``runout/cli.py``.

``add_subcommands(subparsers)`` adds them to an argparse subparsers object; each sets
``func`` to a callable taking the parsed args and returning an exit code. Standalone:
``python -m service.cli serve --local``.
"""

from __future__ import annotations

import argparse
import logging
import sys


def serve(host: str = "127.0.0.1", port: int = 8000, local: bool = False) -> int:
    """Run the API with uvicorn; ``local`` runs jobs in-process on threads (no Redis)."""
    import uvicorn

    from service.app import create_app
    from worker.settings import Settings

    settings = Settings(local=True) if local else Settings()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    uvicorn.run(create_app(settings), host=host, port=port, log_level="info")
    return 0


def worker(concurrency: int = 1, loglevel: str = "info", hostname: str | None = None, warmup: bool = True) -> int:
    """Run a Celery worker consuming the job queue (one job per process of the pool).

    Each pool process compiles the engine's kernels when it starts (``engine.warmup``) unless
    ``warmup`` is false or ``RUNOUT_WARMUP=0``.
    """
    import os

    if not warmup:
        os.environ["RUNOUT_WARMUP"] = "0"  # read by the settings, before they are first built
    from worker.app import app
    from worker.settings import get_settings

    argv = ["worker", f"--concurrency={concurrency}", f"--loglevel={loglevel}", "-Q", get_settings().queue,
            "--without-gossip"]
    if hostname:
        argv.append(f"--hostname={hostname}")
    app.worker_main(argv)
    return 0


def beat(loglevel: str = "info") -> int:
    """Run Celery beat: it sends the schedule tick every RUNOUT_BEAT_TICK_S."""
    from worker.app import app

    app.start(["beat", f"--loglevel={loglevel}"])
    return 0


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``serve``, ``worker`` and ``beat`` on an argparse subparsers object."""
    p = subparsers.add_parser("serve", help="run the REST API (uvicorn)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--local", action="store_true", help="run jobs in-process, without Redis or workers")
    p.set_defaults(func=lambda a: serve(a.host, a.port, a.local))

    p = subparsers.add_parser("worker", help="run a Celery worker")
    p.add_argument("--concurrency", type=int, default=1, help="jobs run at once by this worker (processes)")
    p.add_argument("--loglevel", default="info")
    p.add_argument("--hostname", default=None, help="worker node name (default celery@<host>)")
    p.add_argument("--no-warmup", action="store_true",
                   help="do not compile the engine's kernels when a process starts (also RUNOUT_WARMUP=0)")
    p.set_defaults(func=lambda a: worker(a.concurrency, a.loglevel, a.hostname, not a.no_warmup))

    p = subparsers.add_parser("beat", help="run Celery beat (fires schedules)")
    p.add_argument("--loglevel", default="info")
    p.set_defaults(func=lambda a: beat(a.loglevel))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="runout-service")
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommands(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
