"""The finite-element tier on coarse meshes: assembly against scikit-fem, the mesher and the
elements against elasticity's closed forms, the buckling machinery against Euler-Timoshenko,
the symmetry-reduced domain against a larger one, the paper's design, and failures that must
be errors, never numbers."""

import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

pytest.importorskip("gmsh")
pytest.importorskip("skfem")

from metagen.design import Design  # noqa: E402
from metagen.errors import MetagenError  # noqa: E402
from metagen.fe import (  # noqa: E402
    REDUCED,
    Domain,
    FEError,
    FESolveError,
    MeshingError,
    MeshSize,
    analyze,
    contact_geometry,
)
from metagen.fe import geometry as fe_geometry  # noqa: E402
from metagen.fe.checks import euler_check, tube_check  # noqa: E402
from metagen.fe.elasticity import (  # noqa: E402
    RESIN,
    Assembler,
    closeness,
    skfem_geometric,
    skfem_stiffness,
)
from metagen.fe.geometry import mesh_bar, mesh_design  # noqa: E402
from metagen.fe.solve import Constrained, Frames, compression  # noqa: E402

FE = Path(__file__).resolve().parents[1] / "metagen" / "fe"
CI_SIZE = MeshSize().scaled(2.0)  # coarser than the "coarse" level: CI-fast
# domain checks: hinges resolved (3 elements across a whole ligament, so a domain that does
# not split a hinge at its mid-plane resolves it as well as one that does), the rest coarse
HINGES = MeshSize(across=3.0, h_min=0.12, h_max=6.0, curvature=2.5)


def _paper_with_progress():
    seen = []
    res = analyze(Design(), size=CI_SIZE, progress=lambda f, s: seen.append((f, s)))
    return res, seen


@pytest.fixture(scope="module")
def paper_fe_progress(shared):
    return shared("paper_fe_ci", _paper_with_progress)


@pytest.fixture(scope="module")
def paper_fe(paper_fe_progress):
    return paper_fe_progress[0]


def test_an_analysis_reports_its_progress_stage_by_stage(paper_fe_progress):
    seen = paper_fe_progress[1]
    fractions = [f for f, _ in seen]
    stages = [s for _, s in seen]
    assert stages == ["mesh", "assemble", "compression", "torsion", "buckling", "done"]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0


def _one_layer_reduced():
    return analyze(Design(layers=1), size=HINGES, domain=REDUCED, n_modes=1)


@pytest.fixture(scope="module")
def one_layer_reduced(shared):
    return shared("one_layer_reduced", _one_layer_reduced)


def test_fe_imports_neither_geometry_nor_model():
    for path in FE.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                mod = "." * node.level + (node.module or "")
                carving = ("..part.carve", "..part.measure", "metagen.part.carve")
                assert not mod.startswith((*carving, "..model")), path
                assert not mod.startswith("metagen.model"), path


def test_vectorised_assembly_matches_scikit_fem_to_round_off():
    mesh = mesh_design(Design(), REDUCED, MeshSize(h_min=2.0, h_max=2.0), carve=False)
    asm = Assembler(mesh.nodes, mesh.tets)
    K = asm.stiffness(RESIN)
    assert closeness(skfem_stiffness(mesh.nodes, mesh.tets, RESIN), K) < 1e-12
    u = np.random.default_rng(0).normal(size=3 * mesh.n_nodes)
    KG = asm.geometric(u, RESIN)
    assert closeness(skfem_geometric(mesh.nodes, mesh.tets, asm.stress(u, RESIN)), KG) < 1e-12
    # rigid motions carry no energy; the matrix is symmetric
    rigid = np.cross([0.0, 0.0, 1.0], mesh.nodes).ravel() + np.tile([1.0, 2.0, 3.0], mesh.n_nodes)
    assert np.abs(K @ rigid).max() < 1e-9 * np.abs(K.data).max()
    assert abs(K - K.T).max() < 1e-12 * np.abs(K.data).max()


def test_frames_turn_the_node_blocks_as_the_sparse_products_do():
    """Frames.rotate on the assembler's node-block BSR (the blocks on the angular cuts
    turned, the rest copied) is T^T A T to round-off, with the products' pattern."""
    mesh = mesh_design(Design(), REDUCED, MeshSize(h_min=2.0, h_max=2.0), carve=False)
    asm = Assembler(mesh.nodes, mesh.tets)
    K = asm.stiffness(RESIN)
    frames = Frames(mesh, K)
    assert frames._turned.any() and not frames._turned.all()  # some nodes on the cuts
    u = np.random.default_rng(1).normal(size=3 * mesh.n_nodes)
    for csr, bsr in (
        (K, asm.stiffness(RESIN, bsr=True)),
        (asm.geometric(u, RESIN), asm.geometric(u, RESIN, bsr=True)),
    ):
        assert bsr.format == "bsr" and csr.format == "csr"
        products = (frames.T.T @ csr @ frames.T).tocsr()
        turned = frames.rotate(bsr)
        # the same entries above round-off; fewer stored (what exact arithmetic zeroes)
        assert turned.format == "csr" and turned.nnz <= products.nnz
        big = [(abs(m) > 1e-13 * abs(m).max()).nnz for m in (products, turned)]
        assert big[0] == big[1] and big[1] > 0.9 * products.nnz
        assert closeness(products, turned) < 1e-14
        assert closeness(products, frames.rotate(csr)) == 0.0  # CSR: the products themselves


def test_plain_tube_against_closed_forms():
    """Y A / H with frictionless plates, G J / H with clamped ones. Both exact fields are at
    most quadratic, so P2 holds them: what is left is the curved geometry's error, which
    falls under refinement."""
    d = Design()
    coarse, fine = tube_check(d, 4.0), tube_check(d, 2.0)
    for c in (coarse, fine):
        assert abs(c.axial_error) < 0.01 and abs(c.torsion_error) < 0.01
    assert abs(fine.axial_error) < abs(coarse.axial_error) / 3.0
    assert abs(fine.axial_error) < 1e-5 and abs(fine.torsion_error) < 1e-5


def test_straight_elements_converge_at_the_polygon_rate():
    """Straight-sided P2 meshes of the tube see the inscribed polygon: the area error falls
    as h^2 (so the curved elements' smaller error above is the geometry, not luck)."""
    d = Design()
    errs = []
    for h in (4.0, 2.0):
        mesh = mesh_design(d, REDUCED, MeshSize(h_min=h, h_max=h), curved=False, carve=False)
        errs.append(abs(Assembler(mesh.nodes, mesh.tets).volume * 32 / _tube_volume(d) - 1))
    assert errs[0] > 1e-4
    rate = math.log2(errs[0] / errs[1])
    assert 1.5 < rate < 3.0


def _tube_volume(d: Design) -> float:
    return math.pi * (d.r_outer**2 - d.r_inner**2) * d.total_height


def test_buckling_against_euler_timoshenko():
    bar = euler_check(radius=1.0, length=30.0, h=0.5)
    assert abs(bar.error) < 0.015, bar
    assert bar.load < bar.euler  # shear makes it softer than Euler's


def _agree(small, big, tol=0.01):
    for key in ("Yeff_over_Y", "Gs0_over_Y", "kb_N_m", "delta_b"):
        a, b = small.quantities()[key], big.quantities()[key]
        assert abs(a - b) / b < tol, (key, a, b)
    assert small.mode_family.startswith("twist") and big.mode_family.startswith("twist")


@pytest.mark.slow  # 43 s here: the hinge-resolving mesh of twice the domain
def test_reduced_domain_matches_a_larger_one(one_layer_reduced):
    """1/(4n) of the part (a pore's to a beam's mid-plane, upper half) against 1/(2n) (pore
    to pore, upper half): the beam's mid-plane, where the twist antimirrors, is then inside."""
    big = analyze(Design(layers=1), size=HINGES, domain=Domain(0, 2, True), n_modes=1)
    _agree(one_layer_reduced, big)
    assert one_layer_reduced.mode_family == big.mode_family  # the same parity comes lowest


@pytest.mark.slow
def test_reduced_domain_matches_the_full_height(one_layer_reduced):
    """The mid-height plane (through a pore row for one layer) against the full height."""
    big = analyze(Design(layers=1), size=HINGES, domain=Domain(0, 1, False), n_modes=1)
    _agree(one_layer_reduced, big)


def test_paper_design(paper_fe):
    r = paper_fe
    assert abs(r.Yeff_over_Y - 0.095) / 0.095 < 0.10
    assert r.k_N_per_m == pytest.approx(r.axial_N_per_m * 4 / 8)
    lowest = r.modes[0]
    assert lowest.is_twist and lowest.delta == r.delta_b and r.mode_family == lowest.family
    assert lowest.end_ring_ratio < 0.1  # the end rings stay, the interior ones turn
    assert max(abs(t) for t in lowest.beam_tilt) > 0  # so the beams tilt
    assert 0.001 < r.delta_b < 0.02 and 1e-4 < r.kb_N_m < 2e-3
    assert abs(r.mesh.volume_error) < 3e-3
    assert r.mesh.dofs > 0 and r.seconds["total"] > 0 and r.peak_memory_mb > 0


def test_contact_geometry_from_the_contour():
    g = contact_geometry(Design())
    assert 0.0 < g.theta_c < 0.5 * math.pi
    assert g.alpha == pytest.approx(0.5 * (0.5 * math.pi - g.theta_c))
    assert 0.5 < g.arm_radius_mm < 10.0
    with pytest.raises(FEError, match="no teeth"):
        contact_geometry(Design(a=0.0, b=0.0, c=3.0))


def test_unmeshable_design_is_an_error_with_a_reason():
    d = Design()
    nearly_touching = dataclasses.replace(d, c=d._c_max() - 1e-4)
    with pytest.raises(MeshingError, match="thinnest ligament") as err:
        analyze(nearly_touching, size=CI_SIZE)
    assert isinstance(err.value, MetagenError) and err.value.exit_code == 1
    with pytest.raises(MeshingError, match="does not tile"):
        mesh_design(d, Domain(0, 3, True))


def test_mesher_failure_is_an_error_with_a_reason(monkeypatch):
    def fail(gmsh, size, algorithm_3d=10):
        raise MeshingError("gmsh could not mesh it: Invalid boundary mesh (overlapping)")

    monkeypatch.setattr(fe_geometry, "_generate", fail)
    with pytest.raises(MeshingError, match="could not mesh"):  # each attempt builds the solid
        analyze(Design(layers=1), size=CI_SIZE)


def test_a_failing_3d_mesher_falls_back_to_the_next_algorithm(monkeypatch):
    real = fe_geometry._mesh_limited
    tried = []

    def hxt_fails(design, domain, size, carve, algorithm_3d, limit=None, walls="one"):
        tried.append(algorithm_3d)
        if algorithm_3d == 10:  # what gmsh raised on a valid design
            raise fe_geometry._MesherFailed("HXT 3D mesh failed")
        return real(design, domain, size, carve, algorithm_3d, walls=walls)  # for real

    monkeypatch.setattr(fe_geometry, "_mesh_limited", hxt_fails)
    mesh = mesh_design(Design(layers=1), REDUCED, CI_SIZE)
    assert tried == [10, 10, 1] and mesh.info["algorithm_3d"] == "Delaunay"
    assert "HXT 3D mesh failed" in mesh.info["attempts_failed"][0]
    assert len(mesh.tets) > 0 and mesh.info["wall_size_repair"] == 1.0
    assert mesh.info["wall_surfaces"] == "one"


def test_where_the_periodic_wall_fails_the_wall_in_eighths_meshes_the_same_solid(monkeypatch):
    """A flower-shaped pore's one periodic wall surface defeats gmsh's surface mesher (17 of
    the sweep's 255 designs, every attempt); the same solid with its wall split at the
    contour's mirror lines meshes. Forced here on a design both mesh: the same volume, and
    the same stiffness to the mesh's own noise."""
    one = mesh_design(Design(layers=1), REDUCED, CI_SIZE)
    real = fe_geometry._mesh_limited
    tried = []

    def periodic_fails(design, domain, size, carve, algorithm_3d, limit=None, walls="one"):
        tried.append(walls)
        if walls == "one":
            raise fe_geometry._MesherFailed("Impossible to mesh periodic surface 6")
        return real(design, domain, size, carve, algorithm_3d, walls=walls)

    monkeypatch.setattr(fe_geometry, "_mesh_limited", periodic_fails)
    eighths = mesh_design(Design(layers=1), REDUCED, CI_SIZE)
    assert tried == ["one", "eighths"]
    assert eighths.info["wall_surfaces"] == "eighths"
    assert eighths.info["algorithm_3d"] == "HXT" and eighths.info["wall_size_repair"] == 1.0
    assert "Impossible to mesh periodic surface" in eighths.info["attempts_failed"][0]

    def volume_and_stiffness(m):  # the strain energy of a unit clamped compression
        asm = Assembler(m.nodes, m.tets)
        K = asm.stiffness(RESIN)
        u = Constrained(Frames(m, K), compression(1.0)).solve()
        return asm.volume, float(u @ (K @ u))

    (v1, e1), (v8, e8) = volume_and_stiffness(one), volume_and_stiffness(eighths)
    exact = Design(layers=1).volume_exact / REDUCED.copies(Design(layers=1))
    for v in (v1, v8):  # the solid itself, to the mesh's error (curved P2: -0.11 %, -0.07 %)
        assert v == pytest.approx(exact, rel=2e-3)
    assert e8 == pytest.approx(e1, rel=0.02)


def test_the_contours_eighths_meet_at_its_mirror_lines():
    xy = fe_geometry._contour_samples(Design(a=-0.08, b=0.38, c=3.8))
    pieces = fe_geometry._pieces(xy)
    assert len(pieces) == 8
    assert [p[0] for p in pieces[1:]] == [p[-1] for p in pieces[:-1]]  # closed, in order
    assert pieces[0][0] == 0 and pieces[-1][-1] == len(xy)  # the last closes on the first
    u = np.arctan2(xy[[p[0] for p in pieces], 1], xy[[p[0] for p in pieces], 0])
    assert np.allclose(np.mod(u, 2 * math.pi), np.arange(8) * math.pi / 4, atol=1e-12)


def test_when_every_3d_mesher_fails_the_error_names_each(monkeypatch):
    seen = []

    def fails(design, domain, size, carve, algorithm_3d, limit=None, walls="one"):
        seen.append((size.curvature, algorithm_3d, walls))
        raise fe_geometry._MesherFailed(f"failed with {algorithm_3d}")

    monkeypatch.setattr(fe_geometry, "_mesh_limited", fails)  # every attempt, without gmsh
    with pytest.raises(MeshingError) as err:
        mesh_design(Design(layers=1), REDUCED, CI_SIZE)
    assert len(seen) == len(fe_geometry.ATTEMPTS)
    sizes = [c for c, _code, _w in seen]  # the walls get finer, never coarser
    assert sizes[0] == pytest.approx(CI_SIZE.curvature) and sizes == sorted(sizes)[::-1]
    assert seen[-1] == (pytest.approx(CI_SIZE.curvature * 0.35), 10, "eighths")
    for attempt in (
        "HXT with the walls' size x1",
        "Delaunay with the walls' size x1",
        "HXT with the walls in eighths, size x1",
        "Delaunay with the walls in eighths, size x1",
        "HXT with the walls in eighths, size x0.35",
    ):
        assert attempt in str(err.value)


def test_a_mesher_that_runs_on_is_stopped_and_the_next_attempt_tried(monkeypatch):
    """gmsh can mesh for minutes on a hard model and cannot be interrupted from another
    thread: each attempt runs in a forked child that is killed at the time limit."""
    import time

    def hangs(*args):
        time.sleep(60)

    monkeypatch.setattr(fe_geometry, "_mesh_once", hangs)  # runs in the child
    monkeypatch.setattr(fe_geometry, "mesh_time_limit", lambda design, size: 0.3)
    t0 = time.perf_counter()
    with pytest.raises(MeshingError) as err:
        mesh_design(Design(layers=1), REDUCED, CI_SIZE)
    assert time.perf_counter() - t0 < 10.0
    # HXT and Delaunay on each representation of the walls are each given the time; the
    # finer-wall attempts would take longer
    assert str(err.value).count("did not finish within 0.3 s") == 4
    assert str(err.value).count("not tried (timed out)") == len(fe_geometry.ATTEMPTS) - 4


def _raise(message):
    raise ValueError(message)


def _sleep_then(value):
    import time

    time.sleep(60.0)
    return value


def test_jobs_side_by_side_come_back_by_name_and_fail_as_either_fails():
    """The calibration's two mesh levels and the sensitivity's two hinges run side by side
    (the first job in a forked child where there are two cores): each value under its name;
    what either raised is raised; this side's error stops the child at once; a child that
    dies is an error naming its job."""
    import os
    import time

    from metagen.fe.forked import cores, side_by_side

    out = side_by_side({"child": os.getpid, "here": os.getpid})
    assert out["here"] == os.getpid() and list(out) == ["child", "here"]
    assert (out["child"] != os.getpid()) == (cores() >= 2)
    with pytest.raises(ValueError, match="in the child"):
        side_by_side({"a": lambda: _raise("in the child"), "b": lambda: 2})
    t = time.monotonic()
    with pytest.raises(ValueError, match="in this process"):
        side_by_side({"a": lambda: _sleep_then(1), "b": lambda: _raise("in this process")})
    assert time.monotonic() - t < 30
    if cores() >= 2:
        with pytest.raises(FESolveError, match="the first job stopped"):
            side_by_side({"the first job": lambda: os._exit(3), "b": lambda: 2})
    assert side_by_side({"only": lambda: 3}) == {"only": 3}


def test_the_mesh_time_limit_grows_with_the_work():
    from metagen.fe.geometry import MESH_TIME_LIMIT_S, MeshSize, mesh_time_limit

    coarse = MeshSize().scaled(1.5)
    assert mesh_time_limit(Design(), coarse) == MESH_TIME_LIMIT_S
    assert mesh_time_limit(Design(layers=8), MeshSize()) == 2 * MESH_TIME_LIMIT_S
    assert mesh_time_limit(Design(), MeshSize().scaled(0.5)) > 7 * MESH_TIME_LIMIT_S


def test_later_constraint_sets_take_the_first_ones_node_order():
    """The first factor on a mesh is METIS's; a later one on a subset of the same nodes' dofs
    takes its node order (no METIS): the same solution to round-off, about the same fill,
    each node's dofs together in the order."""
    pytest.importorskip("pypardiso")
    from metagen.fe.factor import Factor, NodeOrder

    m = 13  # 13^3 nodes, three dofs each: above PARDISO_FROM
    lap = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], (m, m))
    eye = sp.eye(m)
    L3 = (
        sp.kron(sp.kron(lap, eye), eye)
        + sp.kron(sp.kron(eye, lap), eye)
        + sp.kron(sp.kron(eye, eye), lap)
        + 0.01 * sp.eye(m**3)
    )
    K = sp.kron(L3, np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 1.0], [0.0, 1.0, 2.0]])).tocsr()
    dofs = np.arange(K.shape[0])
    first = dofs[dofs % 7 != 3]  # two constraint sets: different dofs held
    later = dofs[dofs % 5 != 1]
    known = NodeOrder()
    assert known.order(first // 3) is None  # nothing learned yet
    Factor(K[first][:, first].tocsr(), spd=True, nodes=(known, first // 3))
    order = known.order(later // 3)
    assert sorted(order) == list(range(len(later)))
    pos = (later // 3)[order]
    assert len(np.unique(pos)) == len(np.flatnonzero(np.diff(pos) != 0)) + 1  # nodes together
    Kl = K[later][:, later].tocsr()
    b = np.random.default_rng(1).standard_normal(len(later))
    given = Factor(Kl, spd=True, nodes=(known, later // 3))
    own = Factor(Kl, spd=True)
    assert given._an.iparm[4] == 1 and own._an.iparm[4] == 0
    x, y = given.solve(b), own.solve(b)
    assert np.linalg.norm(Kl @ x - b) < 1e-10 * np.linalg.norm(b)
    assert np.allclose(x, y, rtol=0, atol=1e-9 * np.abs(y).max())
    assert given._an.iparm[17] < 1.25 * own._an.iparm[17]  # the factor's entries
    # a node the order never saw: METIS again
    assert NodeOrder().order(later // 3) is None and known.order(np.array([m**3 + 5])) is None


@pytest.mark.parametrize("h, kind", [(1.0, "SuperLU"), (0.5, "PARDISO")])
def test_singular_solve_is_an_error_not_a_number(h, kind):
    """Both factorisations the tier uses (SuperLU for small systems, PARDISO's Cholesky from
    PARDISO_FROM unknowns) factor a singular K_ff without complaint; the probe solve says so."""
    if kind == "PARDISO":
        pytest.importorskip("pypardiso")
    # frictionless plates hold a bar only axially: it can slide and spin
    mesh = mesh_bar(1.0, 10.0, h)
    K = Assembler(mesh.nodes, mesh.tets).stiffness(RESIN)
    held = Constrained(Frames(mesh, K), compression(1.0))
    assert held.factor().kind == kind
    loose = Constrained(Frames(mesh, K), compression(1.0, plates="frictionless"))
    with pytest.raises(FESolveError, match="singular") as err:
        loose.solve()
    assert err.value.exit_code == 1


def test_a_pypardiso_that_moved_its_mkl_handles_gives_superlu_not_a_crash(monkeypatch):
    """metagen borrows two ctypes handles of pypardiso's solver (0.x: a minor release may
    move them): where they are gone, the tier factors with SuperLU, as without pypardiso."""
    pypardiso = pytest.importorskip("pypardiso")
    import scipy.sparse as sp

    from metagen.fe import factor as fa

    class Moved:  # a release whose solver keeps MKL elsewhere
        def __init__(self, mtype):
            self.mtype = mtype

    def fresh():  # the lookups are made once a process
        for name in ("_mkl_found", "_mkl_solver", "_pardiso_library"):
            getattr(getattr(fa, name, None), "cache_clear", lambda: None)()

    monkeypatch.setattr(pypardiso, "PyPardisoSolver", Moved)
    fresh()
    try:
        n = fa.PARDISO_FROM + 10  # large enough for PARDISO
        K = sp.diags([-1.0, 2.5, -1.0], [-1, 0, 1], shape=(n, n), format="csr")
        f = fa.Factor(K)
        b = np.arange(n, dtype=float)
        assert f.kind == "SuperLU" and f.negative == 0
        assert np.linalg.norm(K @ f.solve(b) - b) < 1e-10 * np.linalg.norm(b)
        assert fa.mkl_threads_here(1) == 0  # no MKL to set
        with pytest.raises(ImportError, match="handles"):
            fa._pardiso_library()
    finally:
        monkeypatch.undo()
        fresh()
    assert fa.Factor(K).kind == "PARDISO"


def test_cache_round_trip_and_key(tmp_path, monkeypatch, paper_fe):
    from metagen.fe import FECalibration, cache, cache_key, cached_calibrate

    calls = []

    def fake(design, level="default", **kw):
        calls.append(level)
        return FECalibration(design.to_dict(), paper_fe, None, None, contact_geometry(design))

    monkeypatch.setattr(cache, "calibrate", fake)
    d = Design()
    first, hit1 = cached_calibrate(d, tmp_path, "coarse")
    second, hit2 = cached_calibrate(d, tmp_path, "coarse")
    assert (hit1, hit2) == (False, True) and calls == ["coarse"]
    assert second == first and second.constants == first.constants
    assert cache_key(d, "coarse") != cache_key(dataclasses.replace(d, c=4.6), "coarse")
    assert cache_key(d, "coarse") != cache_key(d, "default")


def test_nothing_is_cached_when_the_calibration_fails(tmp_path):
    from metagen.fe import cached_calibrate

    d = Design()
    with pytest.raises(MeshingError):
        cached_calibrate(dataclasses.replace(d, c=d._c_max() - 1e-4), tmp_path, "coarse")
    assert not list(tmp_path.iterdir())


def test_what_gmsh_prints_in_the_meshing_child_stays_off_the_console(capfd):
    """gmsh's 3D meshers write their failures ("Found two overlapping facets") straight to
    the C streams; in the forked child that meshes they go to the null device."""
    import os

    from metagen.fe.forked import Forked

    def noisy():
        os.write(1, b"Found two overlapping facets.\n")
        os.write(2, b"PLC Error:  A segment and a facet intersect\n")
        return 7

    assert Forked(lambda: fe_geometry._quiet(noisy)).result(30) == ("ok", 7)
    out, err = capfd.readouterr()
    assert "overlapping" not in out and "PLC" not in err
    # the same without it does reach the console: the check above can fail
    assert Forked(noisy).result(30) == ("ok", 7)
    out, err = capfd.readouterr()
    assert "overlapping" in out and "PLC" in err
