"""Sparse symmetric factorisations with their inertia, shared by the linear and the
nonlinear FE tiers: MKL PARDISO (through pypardiso's library) for large systems, SuperLU
for small ones or where MKL is missing."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import glob
import os
import sys

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import FESolveError

# unknowns: below this SuperLU is as fast. Measured here (one thread) a factorisation and a
# solve, SuperLU / PARDISO / PARDISO on a shared analysis: 3.7k 0.03 / 0.04 / 0.012 s,
# 15k 0.6-0.9 / 0.30 / 0.16 s, the bulk tube's 18k 2.1 / 0.35 / 0.21 s
PARDISO_FROM = 3000
INDEFINITE, SPD = -2, 2  # PARDISO's matrix types: real symmetric indefinite, and positive definite


class Analysis:
    """PARDISO's symbolic phase (METIS ordering and the factor's structure) of one sparsity
    pattern, shared by up to ``SLOTS`` numeric factorisations of that pattern kept at once
    (PARDISO's maxfct / mnum). A path's tangents all have one pattern, and the analysis was
    half of every factorisation: a one-layer wedge's tangent (31 k unknowns) 0.35 s analysed
    and factored, 0.18 s factored on a kept analysis; four layers (72 k) 0.95 s, 0.55 s."""

    SLOTS = 8

    def __init__(
        self,
        A: sp.csr_matrix,
        mtype: int = INDEFINITE,
        order: np.ndarray | None = None,
        keep_order: bool = False,
    ):
        self._lib = _pardiso_library()
        self.n, self.mtype = A.shape[0], mtype
        self.threads = _threads_now()  # MKL's count in the calling thread: see matches()
        self.indptr, self.indices = A.indptr.copy(), A.indices.copy()
        self._ia = (A.indptr + 1).astype(np.int32)
        self._ja = (A.indices + 1).astype(np.int32)
        self._pt = np.zeros(64, dtype=np.int64)
        self._perm = np.zeros(1, np.int32)
        self.order = None  # the elimination order (row at each position), where asked for
        # iparm[0] = 0: the analysis fills every entry with MKL's default for the matrix
        # type (METIS ordering; for an indefinite matrix Bunch-Kaufman pivots within
        # supernodes, perturbed at 1e-8 where too small); iparm[22] returns the number of
        # negative pivots. One default is then changed: iparm[7], the iterative refinement
        # steps, from 2 to 0, which refines only where a pivot was perturbed. Two steps on
        # every solve made each solve three (MKL reports them in iparm[6]): the default
        # mesh's K_ff 90 -> 28 ms a solve, the residual 2.3e-13 either way
        self.iparm = np.zeros(64, dtype=np.int32)
        if order is not None or keep_order:
            # the same defaults, set explicitly (iparm[0] = 1), so that iparm[4] counts: 1
            # takes the caller's elimination order instead of METIS's, 2 returns METIS's
            _mkl_runtime().pardisoinit(
                self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                ctypes.byref(ctypes.c_int32(mtype)),
                self.iparm.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)),
            )
            self.iparm[0] = 1
            if order is not None:
                self._perm = (np.asarray(order) + 1).astype(np.int32)
                self.iparm[4] = 1
            else:
                self._perm = np.zeros(self.n, np.int32)
                self.iparm[4] = 2
        self._free = list(range(self.SLOTS, 0, -1))
        self._call(11, 1, A.data, np.zeros((self.n, 1)))
        if keep_order and order is None:
            self.order = self._perm - 1
        self.iparm[7] = 0

    def matches(self, A: sp.csr_matrix, mtype: int = INDEFINITE) -> bool:
        """Whether a matrix can be factored on this analysis: the same pattern and type, and
        MKL's thread count the same as when it was made. PARDISO sets its parallel work out
        in the analysis: a factorisation on fewer threads than that crashed the process
        (segmentation fault, reproduced by a test), and one on more ran at the old count (the
        paper's coarse tangent, 71,648 unknowns: 0.45 s a factorisation on an analysis made
        on one thread, 0.28 s on one made on two)."""
        return (
            self.threads == _threads_now()
            and mtype == self.mtype
            and A.shape[0] == self.n
            and A.indices.shape == self.indices.shape
            and np.array_equal(A.indptr, self.indptr)
            and np.array_equal(A.indices, self.indices)
        )

    @property
    def free_slots(self) -> int:
        return len(self._free)

    def acquire(self) -> int | None:
        return self._free.pop() if self._free else None

    def release(self, slot: int) -> None:
        try:
            self._call(0, slot, np.zeros(1), np.zeros((self.n, 1)))
        finally:
            self._free.append(slot)

    def _call(self, phase: int, slot: int, data: np.ndarray, b: np.ndarray) -> np.ndarray:
        b = np.asfortranarray(b, dtype=float)
        x = np.zeros_like(b)
        err = ctypes.c_int32(0)
        i32, f64 = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_double)

        def byref(v):
            return ctypes.byref(ctypes.c_int32(v))

        self._lib(
            self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            byref(self.SLOTS),
            byref(slot),
            byref(self.mtype),
            byref(phase),
            byref(self.n),
            data.ctypes.data_as(f64),
            self._ia.ctypes.data_as(i32),
            self._ja.ctypes.data_as(i32),
            self._perm.ctypes.data_as(i32),
            byref(b.shape[1]),
            self.iparm.ctypes.data_as(i32),
            byref(0),
            b.ctypes.data_as(f64),
            x.ctypes.data_as(f64),
            ctypes.byref(err),
        )
        if err.value != 0:
            raise FESolveError(f"PARDISO could not factor the matrix (error {err.value})")
        return x

    def __del__(self):
        # MKL holds PARDISO's factors outside Python's heap: free them with the object, or
        # every factorisation of a long path stays allocated (a coarse run grew to 24 GB)
        try:  # the test too: at interpreter shutdown numpy itself may be half gone
            if getattr(self, "_pt", None) is not None and self._pt.any():
                self._call(-1, 1, np.zeros(1), np.zeros((self.n, 1)))
        except Exception:  # noqa: BLE001 - interpreter shutdown: nothing left to free
            pass


class Patterns:
    """The PARDISO analysis of the last sparsity pattern met: a new pattern (a border that
    gained or lost an entry) or a new MKL thread count (a path that runs beside another
    process and then alone) is analysed anew, the old analysis freed with its last factor."""

    def __init__(self):
        self._last: Analysis | None = None

    def analysis(self, A: sp.csr_matrix, mtype: int = INDEFINITE) -> Analysis:
        if self._last is None or not self._last.matches(A, mtype):
            self._last = Analysis(A, mtype)
        return self._last


class NodeOrder:
    """A fill-reducing elimination order of one mesh's nodes, learned from PARDISO's METIS
    ordering of the first matrix factored and given to every later one on that mesh (the
    same stiffness under other constraints: a subset of the same nodes' dofs). METIS was
    most of a linear analysis's factorisation: on the default mesh's three constraint sets
    0.43-0.66 s of ordering and analysis against 0.25-0.48 s of factoring; with the learned
    order the analysis takes 0.16-0.17 s and the factor holds 0.9-1.6 % more entries."""

    def __init__(self):
        self._rank: np.ndarray | None = None  # each node's first position, inf where unseen

    def order(self, nodes: np.ndarray) -> np.ndarray | None:
        """The elimination order of rows whose nodes are ``nodes`` (row at each position),
        None until learned or where a node was not in the matrix it was learned from."""
        if self._rank is None or len(nodes) == 0 or nodes.max() >= len(self._rank):
            return None
        rank = self._rank[nodes]
        if not np.all(np.isfinite(rank)):
            return None
        # by node, a node's rows in their own order: a node's dofs stay together
        return np.lexsort((np.arange(len(nodes)), rank))

    def learn(self, nodes: np.ndarray, order: np.ndarray) -> None:
        rank = np.full(int(nodes.max()) + 1, np.inf)
        np.minimum.at(rank, nodes[order], np.arange(len(order), dtype=float))
        self._rank = rank


class Factor:
    """A symmetric factorisation with its inertia: MKL PARDISO (symmetric indefinite, or
    Cholesky where ``spd`` says the matrix is positive definite; METIS ordering) for large
    systems where pypardiso is installed, else SuperLU factoring symmetrically without
    pivoting. ``negative``: the number of negative eigenvalues (None where not known).
    ``patterns``: where given, PARDISO's analysis is kept there and shared by every factor
    of the same pattern. A matrix that cannot be factored (singular; not positive definite
    under ``spd``) raises :class:`FESolveError`."""

    def __init__(
        self,
        K: sp.spmatrix,
        patterns: Patterns | None = None,
        *,
        spd: bool = False,
        nodes: tuple[NodeOrder, np.ndarray] | None = None,
    ):
        self.n = K.shape[0]
        self.negative = None
        self.mtype = SPD if spd else INDEFINITE
        try:
            if self.n < PARDISO_FROM:
                raise ImportError  # small: SuperLU is faster
            _pardiso_library()
        except ImportError:
            self._superlu(K)
        else:
            self._pardiso(K, patterns or Patterns(), nodes)

    def _pardiso(self, K, patterns: Patterns, nodes=None):
        self.kind = "PARDISO"
        # scaling with weighted matching, which this once asked for without effect, factored
        # a 45k tangent 1.5x slower here for the same residual (2.9e-12 against 3.4e-12); the
        # residual decides convergence anyway, so a perturbed pivot costs iterations, not
        # accuracy
        A = sp.triu(K, format="csr")
        A.sort_indices()
        if nodes is not None:  # ``nodes``: (the mesh's order, each row's node)
            known, rows = nodes
            order = known.order(rows)
            an = Analysis(A, self.mtype, order=order, keep_order=order is None)
            if order is None:
                known.learn(rows, an.order)
        else:
            an = patterns.analysis(A, self.mtype)
        slot = an.acquire()
        if slot is None:  # every slot holds a live factor: this one analyses on its own
            an = Analysis(A, self.mtype)
            slot = an.acquire()
        self._an, self._data = an, np.ascontiguousarray(A.data, dtype=float)
        try:
            an._call(22, slot, self._data, np.zeros((self.n, 1)))
        except FESolveError:
            an._free.append(slot)
            raise
        self._slot = slot
        # a Cholesky factor exists only for a positive definite matrix
        self.negative = 0 if self.mtype == SPD else int(an.iparm[22])

    def _superlu(self, K):
        self.kind = "SuperLU"
        try:
            lu = spla.splu(
                sp.csc_matrix(K),
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:
            raise FESolveError(f"the matrix is singular ({exc})") from exc
        if np.array_equal(lu.perm_r, lu.perm_c):
            self.negative = int(np.sum(lu.U.diagonal() < 0.0))
        self._lu = lu

    def __del__(self):
        slot = getattr(self, "_slot", None)
        if slot is not None:
            try:
                self._an.release(slot)
            except Exception:  # noqa: BLE001 - interpreter shutdown: nothing left to free
                pass

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.kind == "PARDISO":
            b = np.asarray(b, float)
            x = self._an._call(33, self._slot, self._data, b.reshape(self.n, -1))
            return x.reshape(b.shape)
        return self._lu.solve(b)


@contextlib.contextmanager
def mkl_threads(n: int):
    """MKL (PARDISO) on at most ``n`` threads in the calling thread for the block, where MKL
    is there. For work run side by side in processes: MKL's OpenMP threads spin for a while
    after each parallel region, so two processes with two threads each on two cores steal
    each other's time. Here `metagen calibrate --no-sensitivity` (its two mesh levels side
    by side) reported 12.3-14.7 s with MKL's default two threads a process and 10.8-12.2 s
    with MKL_NUM_THREADS=1 (four runs each, alternating; user CPU 24-28 s against 19-23 s)."""
    before = mkl_threads_here(n)
    try:
        yield
    finally:
        mkl_threads_here(before)


def mkl_threads_here(n: int) -> int:
    """Set MKL's thread count for the calling thread (0: the process's own count again);
    returns the previous setting (0 where none was set, or where there is no MKL)."""
    try:
        lib = _mkl_runtime()
    except ImportError:  # no MKL: SuperLU, which runs on one thread
        return 0
    return int(lib.MKL_Set_Num_Threads_Local(ctypes.c_int(n)))


def _threads_now() -> int:
    """MKL's thread count in the calling thread (as :func:`mkl_threads_here` sets it)."""
    return int(_mkl_runtime().MKL_Get_Max_Threads())


def _mkl_runtime():
    """MKL's runtime library (ctypes), found once a process (see :func:`_pardiso_library`)."""
    return _mkl_solver().libmkl


def _mkl_solver():
    """pypardiso's solver, whose two ctypes handles (``libmkl``, ``_mkl_pardiso``) are
    borrowed; ImportError (so SuperLU instead) without pypardiso or MKL, or where a
    pypardiso release no longer holds them so. Found, or not, once a process."""
    found = _mkl_found()
    if isinstance(found, ImportError):
        raise found
    return found


@functools.cache
def _mkl_found():
    try:
        import pypardiso
    except ImportError as exc:
        return exc
    if not os.environ.get("PYPARDISO_MKL_RT"):
        # where the mkl wheel puts it first: the recursive walk of site-packages took
        # 0.2-0.7 s here, a calibration's tenth
        found = sorted(glob.glob(f"{sys.prefix}/[Ll]ib*/*mkl_rt*"), key=len) or sorted(
            glob.glob(f"{sys.prefix}/[Ll]ib*/**/*mkl_rt*", recursive=True), key=len
        )
        if found:
            os.environ["PYPARDISO_MKL_RT"] = found[0]
    try:
        solver = pypardiso.PyPardisoSolver(mtype=-2)
        solver.libmkl, solver._mkl_pardiso  # noqa: B018 - the handles borrowed
    except (AttributeError, OSError) as exc:  # a release that moved them, or no MKL to load
        return ImportError(f"pypardiso's MKL handles are not where metagen borrows them: {exc}")
    return solver


@functools.cache
def _pardiso_library():
    """MKL's PARDISO entry point, found once a process (ImportError without pypardiso).
    pypardiso looks for MKL's runtime on every solver it makes (ctypes' find_library, then
    a recursive glob of the environment): 0.3 s a factorisation here, which a nonlinear path
    pays hundreds of times. Its own variable, PYPARDISO_MKL_RT, skips the search; set it to
    what that search would find, then borrow the loaded library's PARDISO."""
    return _mkl_solver()._mkl_pardiso


def factor(K: sp.spmatrix, patterns: Patterns | None = None, *, spd: bool = False) -> Factor:
    return Factor(K, patterns, spd=spd)
