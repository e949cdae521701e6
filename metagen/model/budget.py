"""The wall-clock budget every solve of the model honours: :func:`time_budget` around a
computation, :func:`out_of_time` in every solver loop."""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from contextvars import ContextVar


# ------------------------------------------------------------------------- the time budget
class Budget:
    """A wall-clock budget for everything solved inside :func:`time_budget`.

    ``hit`` becomes True the first time a loop finds it spent; the loops then stop (Newton
    leaves its problems unconverged, releases are skipped), so every call returns, and says
    that it ran out through ``converged`` / ``stable``.
    """

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self.end = math.inf if seconds is None else time.perf_counter() + seconds
        self.hit = False

    def spent(self) -> bool:
        if time.perf_counter() > self.end:
            self.hit = True
        return self.hit


_UNBOUNDED = Budget(None)  # outside any time_budget: never spent
_BUDGET: ContextVar[Budget | None] = ContextVar("metagen_model_budget", default=None)


@contextmanager
def time_budget(seconds: float | None):
    """Bound the wall time of the solves inside the block (None: no bound of its own; an
    enclosing budget still applies, and the tighter one wins). Yields the :class:`Budget`."""
    outer = _BUDGET.get() or _UNBOUNDED
    budget = Budget(seconds)
    budget.end = min(budget.end, outer.end)
    token = _BUDGET.set(budget)
    try:
        yield budget
    finally:
        _BUDGET.reset(token)
        if budget.hit and outer.seconds is not None and time.perf_counter() > outer.end:
            outer.hit = True


def out_of_time() -> bool:
    """Whether the current :func:`time_budget` is spent."""
    return (_BUDGET.get() or _UNBOUNDED).spent()
