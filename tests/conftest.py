import fcntl
import os
import pickle
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, os.path.dirname(__file__))
# one BLAS / MKL thread a core: xdist's workers each ran a pool as large as the machine, so
# on 2 cores the FE tests' factorisations fought for them (the suite 274 s against 154 s,
# measured back to back). Set before numpy loads; a value the caller set is kept.
_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _workers > 1:
    _threads = str(max(1, (os.cpu_count() or 1) // _workers))
    for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_name, _threads)
# the tests never read or fill the user's own FE cache; the xdist workers of one run share
# one (its entries are written atomically), so an FE calibration runs once a run. The
# process that starts the run makes it (its workers inherit the variable) and removes it
# when the run ends: a folder a run left behind each time had piled up 175 of them in /tmp
_OWN_CACHE = None
if not os.environ.get("METAGEN_TEST_RUN_CACHE"):
    _OWN_CACHE = tempfile.mkdtemp(prefix="metagen-test-cache-")
    os.environ["METAGEN_TEST_RUN_CACHE"] = _OWN_CACHE
os.environ["METAGEN_CACHE"] = os.environ["METAGEN_TEST_RUN_CACHE"]

from metagen.api import build  # noqa: E402
from metagen.design import Design  # noqa: E402

try:
    from hypothesis import settings

    # CI draws the same examples every run (no flaky reds); "long" explores afresh
    settings.register_profile("ci", max_examples=12, deadline=None, derandomize=True)
    settings.register_profile("long", max_examples=500, deadline=None)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
except ImportError:  # hypothesis is a test extra
    pass


def pytest_unconfigure(config):
    """The run's FE cache goes with the run (in the process that made it: the controller,
    after its workers are done)."""
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
        os.environ.pop("METAGEN_TEST_RUN_CACHE", None)


def pytest_report_header(config):
    """The versions of metagen's dependencies this run resolved, first thing in the log (a CI
    run's are what constraints.txt pins once it is green)."""
    from importlib.metadata import PackageNotFoundError, requires, version

    names = []
    for req in requires("metagen") or []:
        if "extra ==" in req and "test" not in req:
            continue
        name = req.split(";")[0].split("[")[0]
        for sep in "<>=!~ ":
            name = name.split(sep)[0]
        try:
            names.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            names.append(f"{name} (missing)")
    return "metagen's dependencies: " + ", ".join(names)


@pytest.fixture(scope="session")
def paper():
    return Design()


@pytest.fixture(scope="session")
def paper_build(paper):
    return build(paper)


@pytest.fixture(scope="session")
def shared(tmp_path_factory):
    """``shared(name, fn)``: fn() computed once for the whole run, however many xdist workers
    ask (the first computes it under a file lock, the others load its pickle), so an
    expensive FE analysis is not repeated on every worker its tests land on."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the folder all workers of this run share
    folder = Path(root) / "shared-results"
    folder.mkdir(exist_ok=True)

    def get(name: str, fn):
        target = folder / f"{name}.pkl"
        with open(folder / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if target.exists():
                return pickle.loads(target.read_bytes())
            value = fn()
            tmp = target.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(value))
            tmp.replace(target)
            return value

    return get
