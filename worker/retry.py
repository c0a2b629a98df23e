"""One backoff policy for retrying I/O: the Celery tasks (``worker/tasks.py``, a task retried
with ``countdown=backoff_s(n)``) and the in-process threads of ``serve --local``
(``worker/local.py``, ``retry_io``) wait the same 1, 2, 4 ... s, at most ``MAX_BACKOFF_S``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
MAX_BACKOFF_S = 60.0

log = logging.getLogger("runout.worker")


def backoff_s(retry: int) -> float:
    """Seconds to wait before retry number ``retry`` + 1 (``retry`` = retries done so far)."""
    return min(MAX_BACKOFF_S, 2.0 ** max(0, retry))


def retry_io(fn: Callable[[], T], retries: int, give_up: Callable[[OSError], T],
             sleep: Callable[[float], None] = time.sleep) -> T:
    """``fn()``, called again after an ``OSError`` up to ``retries`` times with ``backoff_s``
    between; after the last failure, ``give_up(error)``."""
    attempt = 0
    while True:
        try:
            return fn()
        except OSError as e:
            if attempt >= retries:
                return give_up(e)
            log.warning("I/O error, retry %d of %d in %g s: %s", attempt + 1, retries, backoff_s(attempt), e)
            sleep(backoff_s(attempt))
            attempt += 1
