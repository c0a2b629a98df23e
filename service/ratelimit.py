"""Per-office rate limit of submissions (``RUNOUT_RATE_LIMIT`` per minute, per API process).

A sliding window of the last minute's submission times per office; one over the limit is
answered 429 with ``Retry-After`` (seconds until the oldest submission in the window leaves
it). Kept in the process, so it holds while Redis is down; with several API processes behind
a balancer each counts its own share.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Annotated

from fastapi import Depends, Request

from service.auth import office_of
from service.errors import ApiError

WINDOW_S = 60.0


class RateLimiter:
    def __init__(self, per_minute: int, clock=time.monotonic):
        self.limit = per_minute
        self.clock = clock
        self._seen: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def check(self, office: str) -> float | None:
        """Count a submission; None if allowed, else the seconds to wait."""
        if self.limit <= 0:
            return None
        now = self.clock()
        with self._lock:
            q = self._seen.setdefault(office, deque())
            while q and q[0] <= now - WINDOW_S:
                q.popleft()
            if len(q) >= self.limit:
                return max(0.0, q[0] + WINDOW_S - now)
            q.append(now)
            return None


class TooManyRequests(ApiError):
    status, type = 429, "rate_limited"


async def rate_limited(request: Request, office: Annotated[str, Depends(office_of)]) -> str:
    """FastAPI dependency of the submitting routes: the office, or 429 with Retry-After."""
    limiter: RateLimiter = request.app.state.ctx.limiter
    wait = limiter.check(office)
    if wait is not None:
        secs = max(1, math.ceil(wait))
        raise TooManyRequests(f"more than RUNOUT_RATE_LIMIT = {limiter.limit} submissions in a minute for office "
                              f"{office}; retry in {secs} s", field="Authorization",
                              headers={"Retry-After": str(secs)})
    return office
