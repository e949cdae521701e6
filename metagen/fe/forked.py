"""Work in a forked child: with a time limit, and beside the parent's own.

gmsh's mesher cannot be interrupted from another thread, and a gmsh abort takes its process
down; a forked child can be killed at a deadline and can die alone. The FE tier also runs
its two mesh levels side by side this way on a machine with more than one core. A plain
``os.fork`` (a Dask worker is a daemonic process, which multiprocessing does not let have
children); the result, or the exception raised, comes back pickled through a pipe.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import time
from collections.abc import Callable


class Forked:
    """``fn()`` running in a forked child from construction; :meth:`result` waits for it."""

    def __init__(self, fn: Callable[[], object]):
        self._rfd, wfd = os.pipe()
        self._pid = os.fork()
        if self._pid == 0:  # the child: run, send, leave without the parent's cleanups
            code = 0
            try:
                os.close(self._rfd)
                try:
                    out = ("ok", fn())
                except BaseException as exc:  # the parent raises it
                    out = ("raised", exc)
                try:
                    data = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
                except Exception as exc:  # an unpicklable result or exception
                    data = pickle.dumps(("raised", RuntimeError(f"{type(exc).__name__}: {exc}")))
                with os.fdopen(wfd, "wb") as f:
                    f.write(data)
            except BaseException:
                code = 1
            finally:
                os._exit(code)
        os.close(wfd)

    def result(
        self, limit: float | None = None, *, tick: Callable[[], object] | None = None
    ) -> tuple[str, object]:
        """("ok", value), ("raised", exception), ("timeout", seconds) past ``limit``, or
        ("died", None) when the child ended without a word (a crash in a C library).
        ``tick``, when given, is called about once a second while the child works (a
        progress bar's update)."""
        chunks = []
        deadline = None if limit is None else time.monotonic() + limit
        out: tuple[str, object] = ("timeout", limit)
        try:
            while True:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    break
                wait = left if tick is None else min(1.0, 1.0 if left is None else left)
                if not select.select([self._rfd], [], [], wait)[0]:
                    if tick is not None and (deadline is None or time.monotonic() < deadline):
                        tick()
                        continue
                    break
                chunk = os.read(self._rfd, 1 << 20)
                if not chunk:  # the child closed its end: whole, or it died
                    try:
                        out = pickle.loads(b"".join(chunks))
                    except Exception:
                        out = ("died", None)
                    break
                chunks.append(chunk)
        finally:
            os.close(self._rfd)
            self._rfd = None
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(self._pid, 0)
        return out

    def stop(self) -> None:
        """Kill the child and forget it (the caller is leaving: an error, an interrupt);
        nothing where its result was taken already."""
        if self._rfd is not None:
            self.result(0.0)


def side_by_side(jobs: dict[str, Callable[[], object]]) -> dict[str, object]:
    """Each job's value by its name. Where there are two cores the first runs in a forked
    child beside this process, which runs the rest; each process holds MKL to one thread
    while both work (MKL's spinning threads would take each other's cores). Else one after
    the other here. What a job raised is raised here; where this process's side raises, the
    child is stopped; a child that ends without a word is an FESolveError naming its job."""
    from .errors import FESolveError
    from .factor import mkl_threads

    names = list(jobs)
    if len(names) < 2 or cores() < 2:
        return {name: jobs[name]() for name in names}

    def alone(fn):
        with mkl_threads(1):
            return fn()

    child = Forked(lambda: alone(jobs[names[0]]))
    try:
        here = {name: alone(jobs[name]) for name in names[1:]}
    except BaseException:
        child.stop()
        raise
    status, value = child.result()
    if status == "raised":
        raise value
    if status != "ok":
        raise FESolveError(f"{names[0]} stopped ({status}) in its process beside this one")
    return {names[0]: value, **here}


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
