"""A resumable sweep runner, in-process or on Dask, streaming each finished task's rows to a
CSV (the only place a sweep writes): the file holds whole tasks only, so an interrupted sweep
resumes where it stopped. Also the CSV cells such sweeps write (never 'nan').

Used by :mod:`metagen.search.maps` for maps; any picklable per-task function will do (an FE
calibration a point, say). A script that starts the local cluster needs the
``if __name__ == "__main__":`` guard (its workers are spawned processes).
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError

SCHEDULER_TIMEOUT_S = 10  # connecting to a --scheduler that does not answer


# ----------------------------------------------------------------------------- CSV cells
def cell(v) -> str:
    """One CSV cell: '' for None (never 'nan'), true/false, exact floats (repr)."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return repr(v) if math.isfinite(v) else ""
    return " ".join(str(v).splitlines())  # one line a row: resume and reorder read lines


def csv_bytes(rows: Sequence[dict], columns: Sequence[str], header: bool = True) -> bytes:
    """Rows as CSV (text cells as :func:`cell` writes them)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(columns)
    for r in rows:
        w.writerow([cell(r.get(c)) for c in columns])
    return buf.getvalue().encode()


def read_csv_text(text: str) -> tuple[list[str], list[dict]]:
    """(header, rows as dicts of text cells) of CSV text this module wrote."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader, [])
    return header, [dict(zip(header, r, strict=True)) for r in reader]


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    """(header, rows as dicts of text cells) of a CSV file this module wrote."""
    return read_csv_text(Path(path).read_text(encoding="utf-8"))


def iter_csv(path: Path):
    """The rows of a CSV file as dicts of text cells, one at a time."""
    with open(path, newline="", encoding="utf-8") as f:
        yield from csv.DictReader(f)


# ----------------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class Task:
    """One unit of a sweep: ``key`` (stable across runs; written in the key column of each of
    its rows), the ``payload`` its function takes, and ``n``, how many rows it gives (None:
    not known), by which resume tells a whole chunk from a torn one."""

    key: str
    payload: object
    n: int | None = None


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did: the CSV (every task's rows, in task order), how many tasks
    were computed now and how many were already in the file, and the seconds. Read the rows
    with :func:`iter_csv`."""

    csv_path: Path
    computed: int
    resumed: int
    seconds: float


def _key_of(line: bytes, index: int) -> str:
    """The key cell of one CSV line."""
    if index == 0 and not line.startswith(b'"'):
        return line[: line.find(b",")].decode() if b"," in line else line.decode()
    return next(csv.reader([line.decode("utf-8")]))[index]


def _existing(csv_path: Path, columns, key, tasks, check):
    """(keys of the tasks already whole in ``csv_path``, the file's mended bytes when it
    needs mending, else None). A torn last line and the rows of a torn task are left out; a
    file of another sweep is refused. Reads only, a task's rows at a time: the caller mends."""
    if not csv_path.exists():
        return set(), csv_bytes([], columns)  # a new file: its header
    data = csv_path.read_bytes()
    size = len(data)
    if data and not data.endswith(b"\n"):  # a row cut short by an interruption
        data = data[: data.rfind(b"\n") + 1]
    if not data:
        return set(), csv_bytes([], columns)
    again = "Remove it to start afresh, or write to another folder."
    reader = csv.reader(io.StringIO(data.decode("utf-8")))
    header = next(reader)
    if header != list(columns):
        raise ParameterError(
            "existing CSV",
            str(csv_path),
            "one written by this same sweep (its columns differ)",
            again,
        )
    known = {t.key: t for t in tasks}
    counts: dict[str, int] = {}
    k_at = header.index(key)
    block_key, block = None, []

    def close_block():
        if block_key is not None:
            counts[block_key] = counts.get(block_key, 0) + len(block)
            if check is not None:
                check(block_key, block)

    for fields in reader:  # each task's rows are one block: check them block by block
        k = fields[k_at]
        if k not in known:
            raise ParameterError(
                "existing CSV",
                str(csv_path),
                f"rows of this sweep's tasks only (it has {key} = {k!r}, which this sweep has not)",
                again,
            )
        if k != block_key:
            close_block()
            block_key, block = k, []
        block.append(dict(zip(header, fields, strict=True)))
    close_block()
    whole = {k for k, n in counts.items() if known[k].n is None or n == known[k].n}
    if whole == set(counts) and len(data) == size:
        return whole, None
    lines = data.split(b"\n")[:-1]
    keep = [lines[0], *(ln for ln in lines[1:] if _key_of(ln, k_at) in whole)]
    return whole, b"\n".join(keep) + b"\n"


def _append(fd: int, data: bytes) -> None:
    """One block of whole rows, written and synced before the next."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]
    os.fsync(fd)


def run_sweep(
    tasks: Sequence[Task],
    fn: Callable[[object], list[dict]],
    csv_path: Path,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    columns: Sequence[str],
    key: str = "chunk",
    check: Callable[[str, list[dict]], None] | None = None,
    engine: str = "dask",
    n_workers: int | None = None,
    processes: bool = True,
    client=None,
) -> SweepResult:
    """Run ``fn(task.payload) -> rows`` for every task, streaming each finished task's rows
    into ``csv_path`` (one appended, synced block per task, so an interrupted file holds
    whole tasks) and resuming: tasks whose rows are already whole in the file are skipped.
    When every task is done the file is rewritten (atomically) in task order, so a resumed
    or distributed sweep ends with the same bytes as a serial one.

    ``engine``: "dask" (``client``, else ``Client(scheduler)`` when a scheduler address is
    given, else a ``LocalCluster`` of ``n_workers`` single-threaded workers, processes by
    default, as expensive per-point work needs) or "serial" (this process, no Dask). ``fn``
    must be picklable for process workers (a module-level function, importable where the
    workers run), and a script that starts the local cluster needs the
    ``if __name__ == "__main__":`` guard (workers are spawned). ``check(key, rows)`` may
    refuse rows already in the file (see :func:`grid_check`). ``progress(done, total)``
    counts tasks. Nothing is written before the cluster is reached.
    """
    if engine not in ("dask", "serial"):
        raise ParameterError("engine", engine, "dask or serial")
    from .atomic import ensure_dir, write_bytes

    t0 = time.perf_counter()
    csv_path = Path(csv_path)
    columns = list(columns)
    if key not in columns:
        raise ParameterError("key", key, "one of the columns")
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ParameterError("tasks", "duplicate keys", "one task per key")
    done, mend = _existing(csv_path, columns, key, tasks, check)
    todo = [t for t in tasks if t.key not in done]
    total = len(tasks)
    with _cluster(
        engine if todo else "serial", scheduler, client, n_workers, processes, len(todo)
    ) as cl:
        ensure_dir(csv_path.parent)
        if mend is not None:
            write_bytes(csv_path, mend)
        if progress is not None:
            progress(len(done), total)
        fd = os.open(csv_path, os.O_WRONLY | os.O_APPEND)
        try:

            def finish(task: Task, rows: list[dict]) -> None:
                if task.n is not None and len(rows) != task.n:
                    raise ParameterError(
                        "fn", f"{len(rows)} rows for task {task.key}", f"{task.n} rows"
                    )
                for r in rows:
                    r[key] = task.key
                _append(fd, csv_bytes(rows, columns, header=False))
                done.add(task.key)
                if progress is not None:
                    progress(len(done), total)

            if cl is None:
                for t in todo:
                    finish(t, fn(t.payload))
            else:
                _stream(cl, todo, fn, finish)
        finally:
            os.close(fd)
    _in_task_order(csv_path, columns.index(key), {k: i for i, k in enumerate(keys)})
    return SweepResult(csv_path, len(todo), total - len(todo), time.perf_counter() - t0)


def _in_task_order(csv_path: Path, k_at: int, order: dict) -> None:
    """Rewrite the file (atomically) with its rows in task order, a task's own rows in the
    order its function gave them; left as it is when it is already so."""
    from .atomic import write_bytes

    lines = csv_path.read_bytes().split(b"\n")[:-1]
    rank = [order[_key_of(ln, k_at)] for ln in lines[1:]]
    if all(a <= b for a, b in zip(rank, rank[1:], strict=False)):
        return
    body = [ln for _, ln in sorted(zip(rank, lines[1:], strict=True), key=lambda t: t[0])]
    write_bytes(csv_path, b"\n".join([lines[0], *body]) + b"\n")


ONE_THREAD = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}


@contextlib.contextmanager
def _cluster(engine, scheduler, client, n_workers, processes, n_tasks):
    """The Dask client to run on (None: run serially here); one made here is closed here."""
    if engine == "serial":
        yield None
        return
    if client is not None:
        yield client
        return
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            own = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ParameterError(
                "scheduler",
                scheduler,
                "the address of a running Dask scheduler, e.g. tcp://host:8786",
                f"Connecting failed within {SCHEDULER_TIMEOUT_S} s: {type(exc).__name__}: {exc}",
            ) from None
        with own:
            yield own
        return
    import dask

    n = n_workers or max(1, min(os.cpu_count() or 1, n_tasks))
    # one BLAS / OpenMP thread a worker, as one Dask thread each: n workers each running a
    # pool as large as the machine fight for its cores (the FE tier's factorisations, the
    # test suite's 274 s against 154 s). Dask's nanny sets this by default; a user's own
    # Dask config may not, so it is set here for the workers spawned here
    environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **ONE_THREAD}
    with (
        dask.config.set({"distributed.nanny.pre-spawn-environ": environ}),
        _quiet("distributed"),
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=processes,
            dashboard_address=":0",  # any free port: 8787 may be taken by another cluster
        ) as cluster,
        Client(cluster) as own,
    ):
        if processes:  # Ctrl-C stops this process, which closes the workers cleanly
            own.run(_quiet_worker)
        yield own


def _quiet_worker() -> None:
    """In a local worker process: no KeyboardInterrupt of its own, and no log of its own.
    A task's failure reaches the caller as its future's exception; what a worker logs
    besides is about its link to the scheduler (a heartbeat that found the stream closed
    while the cluster shut down, logged as an ERROR with a traceback: seen on 2026-12-17 in
    `metagen bench design --verify`), no news to the user."""
    import logging
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


@contextlib.contextmanager
def _quiet(name: str):
    """Only errors from logger ``name`` while a cluster of our own runs and closes (its
    teardown warnings after an interruption are expected, and no news to the user)."""
    import logging

    log = logging.getLogger(name)
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def _stream(client, todo, fn, finish) -> None:
    """Submit every task and hand each one's rows to ``finish`` as it completes."""
    from dask.distributed import as_completed

    run = uuid.uuid4().hex[:8]  # unique keys: a shared scheduler may hold an older run's
    futures = client.map(
        fn, [t.payload for t in todo], key=[f"metagen-{run}-{t.key}" for t in todo], pure=False
    )
    which = {f.key: t for f, t in zip(futures, todo, strict=True)}
    try:
        for fut, rows in as_completed(futures, with_results=True):
            finish(which[fut.key], rows)
    except BaseException:
        client.cancel(futures)
        raise


def cluster(scheduler: str | None = None, n_workers: int | None = None, n_tasks: int = 1):
    """A Dask client for ``n_tasks`` independent tasks (a context manager): the scheduler's
    when an address is given, else a local cluster of single-threaded process workers, one
    a core up to ``n_tasks``. The same cluster :func:`run_sweep` runs on."""
    return _cluster("dask", scheduler, None, n_workers, True, n_tasks)
