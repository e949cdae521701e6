"""The rheometer's experiments by nonlinear FE on the design's own geometry.

**Domain.** The linear tier's wedge (pi / n wide, between a pore's and a beam's mid-planes)
over the full height: its upper half as the linear tier meshes it, the lower half its mirror
image. The compressed state is mirror-symmetric about both cuts and about mid-height; the
buckling that twists the cylinder (rings turning, odd about mid-height) is antisymmetric about
both. Their sum keeps neither mirror but keeps the product of the two, the half-turn about
each cut's radial line at mid-height (a C2 axis of the part): u(C x) = C u(x). On a cut face
that pairs the point at height z with the one at 2 z_mid - z, which the mirrored mesh holds
node for node; nodes on the axis itself move only radially. The same half-turn carries the
top plate to the bottom one, so the plates approach and turn symmetrically (each by half).
The wedge is 1 / (2 n) of the part; forces and torques are multiplied back.

**Imperfection.** The linear tier's lowest buckling mode of that symmetry class (the twist
family odd about mid-height, on the same mesh), scaled to ``imperfection`` x the thinnest
hinge at its largest, is added to the reference geometry (a stress-free imperfect part).

**Contact.** No contact mechanics: the gap between facing pore walls (pairs of wall nodes
whose outward normals face each other, images across the cuts included) is measured on every
converged state; where it closes the compression stops, and the strain where it reaches zero
(interpolated) is the FE delta_c.

Units inside: mm, N, MPa, rad. Strains are plate approach over h0 as everywhere in metagen.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..design import Design
from .elasticity import Assembler
from .errors import FEError, FESolveError
from .geometry import REDUCED, FEMesh, MeshSize, mesh_design
from .hyper import Hyperelastic
from .material import RESIN, Material
from .nonlinear import CUT, GROW, MAX_ITER, Plates, Problem, Step, follow, free_map, stability_note
from .results import LEVELS
from .solve import ANTI, MIRROR, Conditions, Constrained, Frames, buckling, compression

RHEOMETER_VERSION = 2  # 2: the imperfection's sign fixed (was the eigensolver's)
TORSION_DELTAS = (0.005, 0.03, 0.06, 0.10)
TORSION_PHIS = (0.025, 0.05, 0.075, 0.1)  # rad, the torsion's recorded angles
_FLIP = [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]  # a tet's nodes reordered after a reflection


@dataclass(frozen=True)
class Settings:
    """What a nonlinear run does. ``imperfection``: the seeded mode's largest displacement
    over the thinnest hinge; ``delta_max``: where compression stops without contact."""

    level: str = "coarse"
    imperfection: float = 0.05
    delta_max: float = 0.2
    torsion_deltas: tuple = TORSION_DELTAS
    phi_max: float = 0.1
    phis: tuple = TORSION_PHIS  # the torsion's recorded angles up to phi_max
    first_step: float = 0.002
    largest_step: float = 0.01
    material: Material = RESIN

    def __post_init__(self):
        if self.level not in LEVELS:
            raise FEError(f"unknown mesh level {self.level!r}: expected one of {', '.join(LEVELS)}")
        if not (0.0 <= self.imperfection <= 0.5):
            raise FEError(f"imperfection {self.imperfection!r}: expected 0 .. 0.5 of the hinge")
        if not (0.0 < self.delta_max < 0.5):
            raise FEError(f"delta_max {self.delta_max!r}: expected 0 .. 0.5")
        if not (0.0 < self.phi_max <= 0.5) or not all(0.0 < p <= self.phi_max for p in self.phis):
            raise FEError(
                f"phi_max {self.phi_max!r}, phis {self.phis!r}: expected 0 < phis <= phi_max <= 0.5"
            )
        for d in self.torsion_deltas:
            if not (0.0 <= d <= self.delta_max):
                raise FEError(f"torsion pre-compression {d!r}: expected 0 .. delta_max")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["torsion_deltas"] = list(self.torsion_deltas)
        d["phis"] = list(self.phis)
        return d


# --------------------------------------------------------------------------- the domain
@dataclass
class Wedge:
    """The full-height wedge: nodes, tets, the plates, the C2 ties, the rings' node sets."""

    nodes: np.ndarray
    tets: np.ndarray
    top: np.ndarray
    bottom: np.ndarray
    ties: list
    copies: int
    z_mid: float
    mode: np.ndarray  # the seeded mode (full height, largest displacement 1)
    delta_b_linear: float  # the linear tier's critical strain of that mode
    # the lowest of the family even about mid-height (rings turning most at mid-height, the
    # ends held: the paper's clamped pattern), which the C2 wedge cannot hold
    delta_b_even: float
    upper_nodes: int
    mesh_seconds: float
    cuts: dict  # key -> angle


def _mirror(mesh: FEMesh):
    """The lower half as the mirror image of the upper one about z_mid: (nodes, tets,
    map from upper node to its mirror)."""
    n = mesh.n_nodes
    on_mid = np.zeros(n, bool)
    on_mid[mesh.groups["zmid"]] = True
    low = np.where(on_mid, np.arange(n), -1)
    new = np.flatnonzero(~on_mid)
    low[new] = n + np.arange(len(new))
    X = mesh.nodes
    Xl = X[new].copy()
    Xl[:, 2] = 2.0 * mesh.z_mid - Xl[:, 2]
    nodes = np.vstack([X, Xl])
    tets = np.vstack([mesh.tets, low[mesh.tets][:, _FLIP]])
    return nodes, tets, low


def _odd_mode(design: Design, mesh: FEMesh, mat: Material):
    """The lowest mode of the twist family odd about mid-height on the upper half, its
    critical strain (the linear tier's analysis, restricted to the family the wedge holds),
    and the even family's critical strain (the family it cannot hold)."""
    asm = Assembler(mesh.nodes, mesh.tets)
    frames = Frames(mesh, asm.stiffness(mat))
    dz = design.h0 / 2.0
    u = Constrained(frames, compression(dz)).solve()
    KG = frames.rotate(asm.geometric(u, mat))
    lam, modes = buckling(Constrained(frames, Conditions(ANTI, ANTI, ANTI)), KG, 1)
    even, _ = buckling(Constrained(frames, Conditions(ANTI, ANTI, MIRROR)), KG, 1)
    return modes[:, 0], float(lam[0]), float(even[0])


def wedge(design: Design, settings: Settings) -> Wedge:
    """Mesh the design's wedge at the settings' level and seed its imperfection."""
    t0 = time.perf_counter()
    mesh = mesh_design(design, REDUCED, MeshSize().scaled(LEVELS[settings.level]))
    phi, dlin, deven = _odd_mode(design, mesh, settings.material)
    nodes, tets, low = _mirror(mesh)
    P = phi.reshape(-1, 3)
    mode = np.zeros_like(nodes)
    mode[: mesh.n_nodes] = P
    mode[low] = P * [-1.0, -1.0, 1.0]  # odd about mid-height: u(M x) = -M u(x)
    # the eigensolver's sign is arbitrary: fix it (the largest component positive; the
    # first of equal ones, which is the upper half's for either sign), so that a run, its
    # cache and its twist's sense are reproducible
    big = int(np.argmax(np.abs(mode)))
    mode /= mode.flat[big]
    ties = []
    on_mid = set(mesh.groups["zmid"].tolist())
    on_top = set(mesh.groups["top"].tolist())
    cuts = {}
    for key, (ang, _pore) in mesh.phi_planes.items():
        cuts[key] = ang
        er = np.array([math.cos(ang), math.sin(ang), 0.0])
        C = 2.0 * np.outer(er, er) - np.eye(3)  # the half-turn about the cut's radial line
        for i in mesh.groups[key]:
            i = int(i)
            if i in on_top:
                continue
            if i in on_mid:
                ties.append((i, i, er[:, None]))
            else:
                ties.append((int(low[i]), i, C))
    top = mesh.groups["top"]
    return Wedge(
        nodes=nodes,
        tets=tets,
        top=top,
        bottom=low[top],
        ties=ties,
        copies=2 * design.pores,
        z_mid=mesh.z_mid,
        mode=mode,
        delta_b_linear=dlin,
        delta_b_even=deven,
        upper_nodes=mesh.n_nodes,
        mesh_seconds=time.perf_counter() - t0,
        cuts=cuts,
    )


# ------------------------------------------------------------------------- measurements
class Gap:
    """The smallest gap between facing pore walls, on any deformed state.

    Wall nodes: the boundary faces whose normals are neither radial (the bore and the outer
    surface) nor axial (the plates), off the cut planes. A pair of wall nodes faces each other
    when their outward normals point at each other (n_i . n_j < -0.3, each toward the other);
    the wall nodes near a cut are paired with the half-turn images of those across it too. The
    signed gap of a pair is their separation along the reference direction between them."""

    def __init__(self, nodes: np.ndarray, tets: np.ndarray, cuts: dict, z_mid: float, reach: float):
        faces = np.vstack(
            [tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]
        )
        opp = np.concatenate([tets[:, 3], tets[:, 2], tets[:, 1], tets[:, 0]])
        key = np.sort(faces, axis=1)
        _, first, count = np.unique(key, axis=0, return_index=True, return_counts=True)
        b = first[count == 1]
        F, O = faces[b], opp[b]
        A, B, Cc = nodes[F[:, 0]], nodes[F[:, 1]], nodes[F[:, 2]]
        nrm = np.cross(B - A, Cc - A)
        nrm *= np.sign(np.einsum("ij,ij->i", nrm, A - nodes[O]))[:, None]  # outward
        nrm /= np.linalg.norm(nrm, axis=1)[:, None]
        ctr = (A + B + Cc) / 3.0
        er = np.column_stack([ctr[:, 0], ctr[:, 1], np.zeros(len(ctr))])
        er /= np.linalg.norm(er, axis=1)[:, None]
        wall = (np.abs(np.einsum("ij,ij->i", nrm, er)) < 0.3) & (np.abs(nrm[:, 2]) < 0.95)
        for ang in cuts.values():
            pn = np.array([-math.sin(ang), math.cos(ang), 0.0])
            wall &= np.abs(ctr @ pn) > 1e-6
        idx = F[wall].ravel()
        acc = np.zeros((len(nodes), 3))
        np.add.at(acc, idx, np.repeat(nrm[wall], 3, axis=0))
        self.nodes_idx = np.unique(idx)
        n = acc[self.nodes_idx]
        self.normals = n / np.linalg.norm(n, axis=1)[:, None]
        self.cuts, self.z_mid, self.reach = cuts, z_mid, reach
        X = nodes[self.nodes_idx]
        pts, nr, src, img = [X], [self.normals], [np.arange(len(X))], [np.full(len(X), -1)]
        for k, ang in enumerate(cuts.values()):
            pn = np.array([-math.sin(ang), math.cos(ang), 0.0])
            near = np.abs(X @ pn) < reach
            Xi, ni = self._image(X[near], ang), self._image_vec(self.normals[near], ang)
            pts.append(Xi)
            nr.append(ni)
            src.append(np.flatnonzero(near))
            img.append(np.full(int(near.sum()), k))
        P, N = np.vstack(pts), np.vstack(nr)
        self._src, self._img = np.concatenate(src), np.concatenate(img)
        pairs = cKDTree(P).query_pairs(reach, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        keep = (self._img[i] < 0) | (self._img[j] < 0)  # at least one node of the wedge
        keep &= np.linalg.norm(P[j] - P[i], axis=1) > 1e-3  # not a node and its own image
        d = P[j] - P[i]
        keep &= np.einsum("ij,ij->i", N[i], N[j]) < -0.3
        keep &= np.einsum("ij,ij->i", N[i], d) > 0.0
        keep &= np.einsum("ij,ij->i", N[j], -d) > 0.0
        self.i, self.j = i[keep], j[keep]
        dist = np.linalg.norm(d[keep], axis=1)
        self.dirs = d[keep] / dist[:, None]
        self.initial = float(dist.min()) if len(dist) else math.inf

    def _image(self, X, ang):
        er = np.array([math.cos(ang), math.sin(ang), 0.0])
        C = 2.0 * np.outer(er, er) - np.eye(3)
        Y = X.copy()
        Y[:, 2] -= self.z_mid
        Y = Y @ C.T
        Y[:, 2] += self.z_mid
        return Y

    def _image_vec(self, V, ang):
        er = np.array([math.cos(ang), math.sin(ang), 0.0])
        return V @ (2.0 * np.outer(er, er) - np.eye(3)).T

    def __call__(self, x: np.ndarray) -> float:
        """The smallest signed gap (mm) in the deformed positions x (all nodes)."""
        if not len(self.i):
            return math.inf
        X = x[self.nodes_idx]
        pts = [X]
        for k, ang in enumerate(self.cuts.values()):
            pts.append(self._image(X[self._src[self._img == k]], ang))
        P = np.vstack(pts)
        return float(np.min(np.einsum("ij,ij->i", P[self.j] - P[self.i], self.dirs)))


def ring_rotations(design: Design, X: np.ndarray, u: np.ndarray) -> list[float]:
    """Each horizontal ring's mean rotation about the axis (rad), bottom to top: the mean of
    u_phi / r over the nodes within 8 % of a pitch of the ring's height."""
    x = X + u
    ang = np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(X[:, 1], X[:, 0])
    ang = (ang + math.pi) % (2 * math.pi) - math.pi
    p = design.pitch_z
    out = []
    for j in range(design.layers + 1):
        sel = np.abs(X[:, 2] - j * p) < 0.08 * p
        out.append(float(np.mean(ang[sel])) if sel.any() else math.nan)
    return out


# -------------------------------------------------------------------------- experiments
@dataclass
class Body:
    """The imperfect wedge ready to load: its solid, ties, plates and measurements."""

    design: Design
    settings: Settings
    wedge: Wedge
    X: np.ndarray  # the imperfect reference geometry
    hyper: Hyperelastic
    T: object
    plates: Plates
    gap: Gap
    amplitude_mm: float

    def problem(self, free_rotation: bool = False) -> Problem:
        return Problem(self.hyper, self.T, self.plates, self.wedge.top, free_rotation)


def body(design: Design, settings: Settings, w: Wedge | None = None) -> Body:
    w = w or wedge(design, settings)
    amp = settings.imperfection * design.thinnest_ligament
    X = w.nodes + amp * w.mode
    asm = Assembler(X, w.tets)
    hyper = Hyperelastic(asm, settings.material)
    plates = Plates(X, ((w.top, -0.5, 0.5), (w.bottom, 0.5, -0.5)), clamped=True)
    T = free_map(3 * len(X), plates.dofs(), w.ties)
    reach = max(1.0, 0.6 * design.c)
    return Body(
        design, settings, w, X, hyper, T, plates, Gap(X, w.tets, w.cuts, w.z_mid, reach), amp
    )


def _record(b: Body, st, delta: float, phi: float) -> dict:
    d, n = b.design, b.wedge.copies
    area = math.pi * (d.r_outer**2 - d.r_inner**2)
    Y = b.settings.material.youngs
    x = b.X + st.u.reshape(-1, 3)
    # the part's plate force and torque: copies x the wedge's forces conjugate to the plates'
    # approach and turn (its top plate alone is not the part's: the cuts' ties carry some)
    return {
        "delta": delta,
        "phi_rad": phi,
        "force_N": n * st.dW_ddz,
        "stress_over_Y": n * st.dW_ddz / (area * Y),
        "torque_N_mm": n * st.dW_dtheta,
        "twist_rad": st.theta,
        "ring_rotation_rad": ring_rotations(d, b.X, st.u.reshape(-1, 3)),
        "gap_mm": b.gap(x),
        "iterations": st.iterations,
        "residual": st.residual,
        "negative_eigenvalues": st.negative_eigenvalues,
    }


def _steps(steps: list[Step]) -> list[dict]:
    return [asdict(s) for s in steps]


def compress(b: Body, free_rotation: bool, keep=(), progress=None, checkpoint=None):
    """Compression from rest to delta_max or to the walls' first contact. Returns (records,
    steps, states kept at the ``keep`` strains, stop reason)."""
    s, d = b.settings, b.design
    pr = b.problem(free_rotation)
    h0 = d.h0
    rest = pr.rest()
    targets = sorted({*(float(k) for k in keep if 0 < k < s.delta_max), s.delta_max})
    records, kept, why = [], {}, {"reason": f"reached delta = {s.delta_max:g}"}
    g0 = b.gap(b.X)
    records.append({**_record(b, rest, 0.0, 0.0)})

    def at(prev, delta):
        return pr.solve(delta * h0, prev.theta, prev)

    def seen(delta, st):
        rec = _record(b, st, delta, 0.0)
        rec["twist_rad"] = st.theta if free_rotation else 0.0
        records.append(rec)
        for k in keep:
            if abs(delta - k) < 1e-12:
                kept[float(k)] = st
        if progress is not None:
            progress(delta / s.delta_max)
        if checkpoint is not None:
            checkpoint(records)

    w = 0.5 * (d.r_outer + d.r_inner)  # mm/rad: the plates' twist as a displacement

    def touched():
        if records[-1]["gap_mm"] <= 0.0:
            why["reason"] = "the pore walls touched"
            return True
        return False

    def stop(st):
        if touched():
            return True
        # torque-free, past the onset: the twist runs ahead of the compression, and the
        # strain is no longer a good control (Newton at a fixed gap lands far off)
        b_ = st.before
        if free_rotation and b_ is not None and b_.dz > 0.0:
            if w * abs(st.theta - b_.theta) > ARC_FROM * abs(st.dz - b_.dz):
                why["arc_from"] = st.dz / h0
                return True
        return False

    states, steps = follow(
        pr, targets, at, rest, first=s.first_step, largest=s.largest_step, on_state=seen, stop=stop
    )
    if "arc_from" in why and "touched" not in why["reason"]:
        _arc(pr, states[-2], states[-1], w, h0, s, steps, seen, touched)
    why["initial_gap_mm"] = g0
    return records, steps, kept, why, pr.stats


ARC_FROM = 1.0  # the twist's plate displacement over the compression's, per step
ARC_MIN = 1e-3  # of the first arc step: below this the path gives up


def _arc(pr, before, prev, w, h0, s, steps, seen, touched):
    """Arc length from ``prev`` (on in steps that adapt as follow's do) to delta_max or
    the walls' contact; the last step lands on delta_max exactly (by strain control)."""
    end = s.delta_max * h0
    ds = float(np.hypot(prev.dz - before.dz, w * (prev.theta - before.theta)))
    first, note = (
        ds,
        (
            f"from delta = {prev.dz / h0:.5g} the twist runs ahead of the compression (past the "
            "onset): arc length in the plates' (gap, twist) takes over from strain control"
        ),
    )
    while prev.dz < end - 1e-12:
        try:
            st = pr.solve_arc(prev, before, ds, w)
            if st.dz > end:  # past the end: land on it by strain control from prev
                st = pr.solve(end, prev.theta, prev)
        except FESolveError as exc:
            steps.append(
                Step(
                    prev.dz / h0,
                    False,
                    MAX_ITER,
                    getattr(exc, "residual", None),
                    None,
                    f"{exc}; arc step cut",
                )
            )
            ds *= CUT
            if ds < ARC_MIN * first:
                raise FESolveError(
                    f"the arc-length path stopped at delta = {prev.dz / h0:.6g}: {exc}"
                ) from exc
            continue
        delta = st.dz / h0
        extra = stability_note(prev, st)
        steps.append(
            Step(
                delta,
                True,
                st.iterations,
                st.residual,
                st.negative_eigenvalues,
                "; ".join(x for x in (note, extra) if x),
            )
        )
        note = ""
        st.control = delta
        prev.drop_tangent()
        st.before = prev
        before.before = None
        before, prev = prev, st
        seen(delta, st)
        if touched():
            break
        if st.refreshes <= 2 and st.iterations <= 12:
            ds = min(ds * GROW, s.largest_step * h0)


def twist(b: Body, start, delta: float, progress=None):
    """Torsion at the fixed gap of ``start`` (a converged state at ``delta``): the plates turn
    on from the start's twist by phi up to phi_max; the records' phi is that extra turn."""
    s = b.settings
    pr = b.problem(False)
    dz, theta0 = start.dz, start.theta
    start.control = 0.0
    start.drop_tangent()  # its factor may be a torque-free problem's (one unknown more)
    start.before = None  # and its secant is the compression's
    records = [_record(b, start, delta, 0.0)]
    phis = [p for p in s.phis if p < s.phi_max] + [s.phi_max]

    def at(prev, phi):
        return pr.solve(dz, theta0 + phi, prev)

    def seen(phi, st):
        records.append(_record(b, st, delta, phi))
        if progress is not None:
            progress(phi / s.phi_max)

    _states, steps = follow(pr, phis, at, start, first=phis[0], largest=phis[0], on_state=seen)
    return records, steps, pr.stats


def moduli(design: Design, settings: Settings, records: list[dict], delta: float) -> dict:
    """G_n and G_s by the paper's definitions at the gap h = h0 (1 - delta):
    F_n = G_n J (phi / h)^2, F_s = tau / R = G_s J phi / (R h), from least-squares fits
    F_n = a phi + b phi^2 and tau = c phi + e phi^2 over the recorded angles (a: the linear
    coupling a chiral, buckled state has; G_n from b, G_s from c)."""
    d = design
    J, h = d.polar_moment, d.h0 * (1.0 - delta)
    Y = settings.material.youngs
    phi = np.array([r["phi_rad"] for r in records])
    Fn = np.array([r["force_N"] for r in records]) - records[0]["force_N"]
    tau = np.array([r["torque_N_mm"] for r in records])
    A = np.column_stack([phi, phi**2])
    (a1, b2), *_ = np.linalg.lstsq(A, Fn, rcond=None)
    (c1, _e2), *_ = np.linalg.lstsq(A, tau, rcond=None)
    return {
        "delta": delta,
        "G_n_over_Y": float(b2 * h**2 / J / Y),
        "G_s_over_Y": float(c1 * h / J / Y),
        "F_n_linear_N_per_rad": float(a1),
    }
