"""The finite-element calibration of the spring model for one design.

Three linear analyses of the clamped part (plates bonded to the clamps' end faces, as on the
rheometer), on a symmetry-reduced domain:

- compression: the plates approach by delta h0; the reaction gives the plate-to-plate axial
  stiffness K, Y_eff / Y = K h0 / (A Y) and k = K l / n (n columns of l springs in series);
- torsion: the plates turn by phi; the torque gives K_t, G_s(0) / Y = K_t h0 / (J Y) and
  k_b = K_t l a0^2 / (2 n R^2) (before buckling a beam's lateral stiffness is 2 k_b / a0^2,
  its top moves by R phi / l, R the mean radius);
- linear buckling about the compression state: the lowest critical strains delta_b of the
  twist families (the ring's rotation-symmetric modes; the mid-height plane even or odd), each
  mode described by how its rings turn.

Strains are plate displacement over h0 = layers x pitch_z, as in the spring model and in
:mod:`metagen.model`. Units inside: mm, N, MPa; the results are SI where the name says so.
"""

from __future__ import annotations

import math
import resource
import time

import numpy as np

from ..design import Design
from .contact import contact_geometry
from .elasticity import RESIN, Assembler, Material
from .errors import FEError, FESolveError
from .forked import cores, side_by_side
from .geometry import REDUCED, Domain, FEMesh, MeshSize, mesh_design
from .results import COARSER, LEVELS, FEAnalysis, FECalibration, MeshStats, Mode  # noqa: F401
from .solve import (
    ANTI,
    MIRROR,
    Conditions,
    Constrained,
    Frames,
    buckling,
    compression,
    torsion,
)


# ----------------------------------------------------------------------------- helpers
def _peak_reset() -> None:
    """Reset the kernel's peak-RSS mark so :func:`_peak_mb` measures this call (Linux)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _peak_mb() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _work(frames: Frames, u: np.ndarray) -> float:
    """u^T K u (twice the strain energy) from the rotated stiffness."""
    ul = frames.T.T @ u
    return float(ul @ (frames.K @ ul))


def _signature(mesh: FEMesh, cond: Conditions) -> tuple:
    """The constraint pattern (what is free), so analyses that share it share a factor."""
    kinds = []
    for _key, (_ang, pore) in sorted(mesh.phi_planes.items()):
        kinds.append(cond.phi_pore if pore else cond.phi_beam)
    if mesh.domain.upper_half:
        kinds.append(cond.zmid)
    return (*kinds, cond.plates)


def _families(mesh: FEMesh) -> dict[str, Conditions]:
    """The twist families this domain can hold: antimirror on the angular cuts; on the
    mid-height cut either parity. A full-ring domain holds every mode in one family."""
    if mesh.domain.upper_half:
        return {
            "twist, even about mid-height": Conditions(ANTI, ANTI, MIRROR),
            "twist, odd about mid-height": Conditions(ANTI, ANTI, ANTI),
        }
    return {"twist" if mesh.phi_planes else "all modes": Conditions(ANTI, ANTI, ANTI)}


def describe_mode(
    design: Design, mesh: FEMesh, phi: np.ndarray, delta: float, family: str, parity: int
) -> Mode:
    """Ring rotations (mean u_phi / r over each horizontal beam's mid-plane band), beam tilts
    and the share of the motion that is rigid ring rotation. ``parity`` (+1 even, -1 odd, 0
    none) completes the lower half for a half-height domain."""
    X = mesh.nodes
    r = np.hypot(X[:, 0], X[:, 1])
    U = phi.reshape(-1, 3)
    uphi = (-X[:, 1] * U[:, 0] + X[:, 0] * U[:, 1]) / r
    p, lay = design.pitch_z, design.layers
    rot = np.full(lay + 1, np.nan)
    band = 0.08 * p
    for j in range(lay + 1):
        sel = np.abs(X[:, 2] - j * p) < band
        if sel.sum() >= 3:
            rot[j] = float(np.mean(uphi[sel] / r[sel]))
    if mesh.domain.upper_half:  # rings below mid-height from the parity
        zm = mesh.z_mid
        for j in range(lay + 1):
            jm = int(round((2 * zm - j * p) / p))
            if np.isnan(rot[j]) and 0 <= jm <= lay and not np.isnan(rot[jm]):
                rot[j] = parity * rot[jm]
    rot = np.nan_to_num(rot)
    big = float(np.max(np.abs(rot)))
    # the rings' rigid rotation, interpolated along the beams between them, as a field
    psi = np.interp(X[:, 2], np.arange(lay + 1) * p, rot)
    rigid = psi[:, None] * np.column_stack([-X[:, 1], X[:, 0], np.zeros(len(X))])
    rest = np.sqrt(np.mean(np.sum((U - rigid) ** 2, axis=1)))
    total = np.sqrt(np.mean(np.sum(U**2, axis=1)))
    share = float(1.0 - min(1.0, rest / total)) if total > 0 else 0.0
    if big == 0.0:
        return Mode(delta, family, tuple(float(x) for x in rot), (0.0,) * lay, 0.0, 1.0)
    R = design.mean_radius
    tilt = R * np.diff(rot) / p / big
    end = max(abs(rot[0]), abs(rot[-1])) / big
    return Mode(
        delta,
        family,
        tuple(float(x) for x in rot / big),
        tuple(float(x) for x in tilt),
        share,
        float(end),
    )


# ---------------------------------------------------------------------------- the analysis
# where each stage of an analysis starts, as a fraction of its time (the paper's design,
# default mesh: meshing and the buckling eigenproblems take most of it)
STAGE_STARTS = {"mesh": 0.0, "assemble": 0.3, "compression": 0.4, "torsion": 0.55, "buckling": 0.65}
COARSE_SHARE = 0.4  # of a calibration's time, the coarser mesh's analysis


def analyze(
    design: Design,
    level: str = "default",
    *,
    size: MeshSize | None = None,
    domain: Domain = REDUCED,
    material: Material = RESIN,
    n_modes: int = 3,
    curved: bool = True,
    progress=None,
) -> FEAnalysis:
    """Mesh the design at ``level`` (or an explicit ``size``) and run the three analyses.
    ``progress(fraction, stage)``, when given, is called as each stage starts (the fractions
    are the stages' typical shares of the time).

    Raises :class:`~metagen.fe.errors.MeshingError` or :class:`FESolveError` (never returns a
    number from a failed solve)."""
    custom = size is not None
    if size is None:
        if level not in LEVELS:
            raise FEError(f"unknown mesh level {level!r}: expected one of {', '.join(LEVELS)}")
        size = MeshSize().scaled(LEVELS[level])
    _peak_reset()
    t0 = time.perf_counter()
    secs: dict[str, float] = {}

    def stage(name: str) -> None:
        if progress is not None:
            progress(STAGE_STARTS[name], name)

    stage("mesh")
    mesh = mesh_design(design, domain, size, curved=curved)
    secs["mesh"] = time.perf_counter() - t0
    t = time.perf_counter()
    stage("assemble")
    asm = Assembler(mesh.nodes, mesh.tets)
    K = asm.stiffness(material, bsr=True)  # Frames turns its blocks
    secs["assemble"] = time.perf_counter() - t

    n_ang = 1 if domain.phi_span is None else (2 * design.pores) // domain.phi_span
    n_vert = 2 if domain.upper_half else 1
    h0, Y = design.h0, material.youngs
    area = math.pi * (design.r_outer**2 - design.r_inner**2)
    frames = Frames(mesh, K)
    del K  # the rotated copy is the one used from here on
    cache: dict[tuple, Constrained] = {}

    def constrained(cond: Conditions) -> Constrained:
        key = _signature(mesh, cond)
        if key not in cache:
            cache.clear()  # one factor alive at a time: it is most of the memory
            cache[key] = Constrained(frames, cond)
        return cache[key]

    # compression at unit strain: the domain's plate moves h0 / n_vert
    t = time.perf_counter()
    stage("compression")
    dz = h0 / n_vert
    u = constrained(compression(dz)).solve()
    work = _work(frames, u)  # = reaction x displacement
    axial = work / dz * n_ang / (dz * n_vert)  # N/mm, plate to plate
    KG = frames.rotate(asm.geometric(u, material, bsr=True))
    secs["compression"] = time.perf_counter() - t

    t = time.perf_counter()
    stage("torsion")
    th = 1.0 / n_vert
    ut = constrained(torsion(th)).solve()
    tors = _work(frames, ut) / th * n_ang / (th * n_vert)  # N mm / rad
    secs["torsion"] = time.perf_counter() - t

    t = time.perf_counter()
    stage("buckling")
    found: list[Mode] = []
    fams = _families(mesh)
    # a family that shares the torsion's constraints reuses its factor: run it first
    for name in sorted(fams, key=lambda n: _signature(mesh, fams[n]) not in cache):
        cond = fams[name]
        lam, modes = buckling(constrained(cond), KG, n_modes)
        parity = 0 if not domain.upper_half else (1 if cond.zmid == MIRROR else -1)
        for i in range(len(lam)):
            found.append(describe_mode(design, mesh, modes[:, i], float(lam[i]), name, parity))
    cache.clear()
    secs["buckling"] = time.perf_counter() - t
    found.sort(key=lambda m: m.delta)
    lowest = found[0]
    if not (lowest.delta > 0 and math.isfinite(lowest.delta)):
        raise FESolveError(f"the lowest critical strain is {lowest.delta!r}, not a positive number")
    for name, v in (("axial stiffness", axial), ("torsional stiffness", tors)):
        if not (v > 0 and math.isfinite(v)):
            raise FESolveError(f"the {name} came out as {v!r}: the solve failed")

    l, n, R, a0 = design.layers, design.pores, design.mean_radius, design.pitch_z
    K_si = axial * 1e3  # N/mm -> N/m
    Kt_si = tors * 1e-3  # N mm -> N m
    kb = Kt_si * l * (a0 * 1e-3) ** 2 / (2.0 * n * (R * 1e-3) ** 2)
    copies = domain.copies(design)
    vol_err = (asm.volume * copies - design.volume_exact) / design.volume_exact
    secs["total"] = time.perf_counter() - t0
    if progress is not None:
        progress(1.0, "done")
    return FEAnalysis(
        level="custom" if custom else level,
        domain=domain.name,
        Yeff_over_Y=axial * h0 / (area * Y),
        axial_N_per_m=K_si,
        k_N_per_m=K_si * l / n,
        Gs0_over_Y=tors * h0 / (design.polar_moment * Y),
        torsion_N_m_per_rad=Kt_si,
        kb_N_m=kb,
        delta_b=lowest.delta,
        mode_family=lowest.family,
        modes=tuple(found),
        mesh=MeshStats(
            elements=mesh.n_elements,
            nodes=mesh.n_nodes,
            dofs=3 * mesh.n_nodes,
            size_mm=(size.h_min, size.h_max),
            straightened=int(mesh.info.get("straightened", 0)),
            volume_error=float(vol_err),
            algorithm_3d=str(mesh.info.get("algorithm_3d", "HXT")),
            wall_size_repair=float(mesh.info.get("wall_size_repair", 1.0)),
            wall_surfaces=str(mesh.info.get("wall_surfaces", "one")),
        ),
        seconds=secs,
        peak_memory_mb=_peak_mb(),
    )


def _relative(fine: dict, coarse: dict) -> dict:
    return {k: abs(fine[k] - coarse[k]) / abs(fine[k]) for k in fine}


def calibrate(design: Design, level: str = "default", progress=None, **kw) -> FECalibration:
    """The constants at ``level`` with their convergence against the next coarser level
    (both meshes are run, side by side in a forked child where there are two cores; the
    coarse level has no estimate). θ_c and r come from the
    contour (:func:`~metagen.fe.contact.contact_geometry`); a contour without teeth leaves
    them None with the reason in ``contact_error``. ``progress(fraction, stage)`` as
    :func:`analyze`'s, over both analyses."""
    t0 = time.perf_counter()

    def part(lo: float, hi: float, label: str):
        if progress is None:
            return None
        return lambda f, name: progress(lo + (hi - lo) * f, f"{label} mesh: {name}")

    if level in COARSER and cores() >= 2:  # the coarser level in a forked child, beside this one
        coarser = f"the {COARSER[level]} mesh's analysis"
        done = side_by_side(
            {
                coarser: lambda: analyze(design, COARSER[level], **kw),
                level: lambda: analyze(design, level, progress=part(0.0, 1.0, level), **kw),
            }
        )
        coarse, res = done[coarser], done[level]
    else:
        share = COARSE_SHARE if level in COARSER else 0.0
        coarse = (
            analyze(design, COARSER[level], progress=part(0.0, share, COARSER[level]), **kw)
            if level in COARSER
            else None
        )
        res = analyze(design, level, progress=part(share, 1.0, level), **kw)
    conv = None if coarse is None else _relative(res.quantities(), coarse.quantities())
    try:
        contact, why = contact_geometry(design), None
    except FEError as exc:
        contact, why = None, str(exc)
    return FECalibration(
        design=design.to_dict(),
        result=res,
        coarser=coarse,
        convergence=conv,
        contact=contact,
        contact_error=why,
        seconds=time.perf_counter() - t0,
    )
