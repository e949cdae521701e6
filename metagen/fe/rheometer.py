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
The wedge is 1 / (2 n) of the part; forces and torques are multiplied back. The sector
(``Settings.domain = "sector"``) is one pore pitch over the full height, 1 / n of the part, its
two pore-plane cuts tied by the turn through 2 pi / n: it holds the twist family even about
mid-height too, which the wedge cannot.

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

import functools
import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from ..design import Design
from .elasticity import Assembler
from .errors import FESolveError
from .geometry import REDUCED, FEMesh, MeshSize, mesh_design
from .hyper import Hyperelastic
from .material import Material
from .nonlinear import (
    CUT,
    GROW,
    MAX_ITER,
    PATIENCE,
    Congruence,
    Plates,
    Problem,
    Step,
    follow,
    free_map,
    stability_note,
)
from .results import LEVELS
from .rheometer_settings import (  # noqa: F401 - re-exported
    DOMAINS,
    RHEOMETER_VERSION,
    SEEDS,
    TORSION_DELTAS,
    TORSION_PHIS,
    Settings,
)
from .solve import ANTI, MIRROR, Conditions, Constrained, Frames, buckling, compression

_FLIP = [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]  # a tet's nodes reordered after a reflection
_MZ = np.diag([1.0, 1.0, -1.0])  # the mirror at mid-height (about z_mid)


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
    # how the part continues across the cuts, for the gap: (angle of the cut whose nearby
    # nodes are imaged, Q) with the image Q (x - c) + c, c on the axis at mid-height
    images: list | None = None
    domain: str = "wedge"


def _reflect(nodes: np.ndarray, tets: np.ndarray, on_plane: np.ndarray, M: np.ndarray, c):
    """The mesh and its mirror image x -> M (x - c) + c, sharing the nodes on the mirror
    plane: (nodes, tets, map from each node to its image)."""
    n = len(nodes)
    image = np.where(on_plane, np.arange(n), -1)
    new = np.flatnonzero(~on_plane)
    image[new] = n + np.arange(len(new))
    nodes = np.vstack([nodes, (nodes[new] - c) @ M.T + c])
    return nodes, np.vstack([tets, image[tets][:, _FLIP]]), image


def _mirror(mesh: FEMesh):
    """The lower half as the mirror image of the upper one about z_mid: (nodes, tets,
    map from upper node to its mirror)."""
    on_mid = np.zeros(mesh.n_nodes, bool)
    on_mid[mesh.groups["zmid"]] = True
    return _reflect(mesh.nodes, mesh.tets, on_mid, _MZ, np.array([0.0, 0.0, mesh.z_mid]))


def _unit(mode: np.ndarray) -> np.ndarray:
    """A mode scaled to a largest component of +1: the eigensolver's sign is arbitrary, this
    one is reproducible (the first of equal components, the upper half's for either sign)."""
    return mode / mode.flat[int(np.argmax(np.abs(mode)))]


def _modes(design: Design, mesh: FEMesh, mat: Material):
    """The lowest modes of the two twist families on the upper half (the linear tier's
    analysis): odd about mid-height (the rings turn oppositely above and below it, the
    plates' relative twist; the wedge's family) and even (the rings turn most at mid-height
    with the ends held: the paper's clamped pattern). Returns (odd mode, its critical strain,
    even mode, its critical strain)."""
    asm = Assembler(mesh.nodes, mesh.tets)
    frames = Frames(mesh, asm.stiffness(mat, bsr=True))
    dz = design.h0 / 2.0
    u = Constrained(frames, compression(dz)).solve()
    KG = frames.rotate(asm.geometric(u, mat, bsr=True))
    lam, modes = buckling(Constrained(frames, Conditions(ANTI, ANTI, ANTI)), KG, 1)
    even, emodes = buckling(Constrained(frames, Conditions(ANTI, ANTI, MIRROR)), KG, 1)
    return modes[:, 0], float(lam[0]), emodes[:, 0], float(even[0])


@functools.lru_cache(maxsize=2)
def _quarter(design: Design, level: str, material: Material):
    """The meshed quarter (a pore's mid-plane to a beam's, upper half) and its two families'
    modes: what both domains are made of, kept for the process's next run of the design
    (a resumed or extended run, the other domain) rather than meshed and analysed again."""
    mesh = mesh_design(design, REDUCED, MeshSize().scaled(LEVELS[level]))
    return mesh, _modes(design, mesh, material)


def wedge(design: Design, settings: Settings) -> Wedge:
    """Mesh the design's domain at the settings' level and seed its imperfection."""
    if settings.domain == "sector":
        return sector(design, settings)
    t0 = time.perf_counter()
    mesh, (phi, dlin, _even, deven) = _quarter(design, settings.level, settings.material)
    nodes, tets, low = _mirror(mesh)
    P = phi.reshape(-1, 3)
    mode = np.zeros_like(nodes)
    mode[: mesh.n_nodes] = P
    mode[low] = -P @ _MZ  # odd about mid-height: u(M x) = -M u(x)
    mode = _unit(mode)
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
        images=[
            (ang, 2.0 * np.outer(_radial(ang), _radial(ang)) - np.eye(3)) for ang in cuts.values()
        ],
    )


def _radial(ang: float) -> np.ndarray:
    return np.array([math.cos(ang), math.sin(ang), 0.0])


def _turn(ang: float) -> np.ndarray:
    """The rotation by ``ang`` about the part's axis."""
    c, s = math.cos(ang), math.sin(ang)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sector(design: Design, settings: Settings) -> Wedge:
    """The 2 pi / n sector over the full height: the meshed quarter (a pore's mid-plane to a
    beam's, upper half) mirrored about the beam's plane and then about mid-height. Its two
    cut faces are pore mid-planes, the second the first's image under the turn by 2 pi / n
    node for node (a point of a plane through the axis lands on the same place reflected
    about the beam's plane as turned by twice its angle), tied cyclically: u(R x) = R u(x).
    Nothing else is imposed, so the sector holds both twist families and any state that
    repeats pore by pore; it is twice the wedge."""
    t0 = time.perf_counter()
    mesh, (odd, dlin, even, deven) = _quarter(design, settings.level, settings.material)
    (pore,) = [k for k, (_a, is_pore) in mesh.phi_planes.items() if is_pore]
    (beam,) = [k for k, (_a, is_pore) in mesh.phi_planes.items() if not is_pore]
    a0, ab = mesh.phi_planes[pore][0], mesh.phi_planes[beam][0]
    nb = np.array([-math.sin(ab), math.cos(ab), 0.0])
    Mb = np.eye(3) - 2.0 * np.outer(nb, nb)  # the mirror in the beam's plane
    on_beam = np.zeros(mesh.n_nodes, bool)
    on_beam[mesh.groups[beam]] = True
    origin = np.zeros(3)
    n1, t1, bm = _reflect(mesh.nodes, mesh.tets, on_beam, Mb, origin)
    on_mid = np.zeros(len(n1), bool)
    on_mid[mesh.groups["zmid"]] = True
    on_mid[bm[mesh.groups["zmid"]]] = True
    c = np.array([0.0, 0.0, mesh.z_mid])
    nodes, tets, low = _reflect(n1, t1, on_mid, _MZ, c)

    def extend(phi, z_sign):
        # both families are antisymmetric about the beam's plane, u(Mb x) = -Mb u(x); about
        # mid-height the odd one is too (z_sign -1) and the even one symmetric (+1)
        P = phi.reshape(-1, 3)
        m1 = np.zeros_like(n1)
        m1[: mesh.n_nodes] = P
        m1[bm] = -P @ Mb.T
        m = np.zeros_like(nodes)
        m[: len(n1)] = m1
        m[low] = z_sign * m1 @ _MZ
        return _unit(m)

    seeds = {"odd": (extend(odd, -1.0),), "even": (extend(even, 1.0),)}
    seeds["both"] = seeds["odd"] + seeds["even"]
    mode = _unit(sum(seeds[settings.seed]))
    R = _turn(2.0 * (ab - a0))
    top_upper = np.unique(np.concatenate([mesh.groups["top"], bm[mesh.groups["top"]]]))
    plate = set(top_upper.tolist()) | set(low[top_upper].tolist())
    ties = {}
    for i in mesh.groups[pore]:
        for master, slave in ((i, bm[i]), (low[i], low[bm[i]])):
            if int(master) not in plate:
                ties[int(slave)] = (int(slave), int(master), R)
    return Wedge(
        nodes=nodes,
        tets=tets,
        top=top_upper,
        bottom=low[top_upper],
        ties=list(ties.values()),
        copies=design.pores,
        z_mid=mesh.z_mid,
        mode=mode,
        delta_b_linear=dlin,
        delta_b_even=deven,
        upper_nodes=len(n1),
        mesh_seconds=time.perf_counter() - t0,
        cuts={"start": a0, "end": 2.0 * ab - a0},
        images=[(a0, R), (2.0 * ab - a0, R.T)],
        domain="sector",
    )


# ------------------------------------------------------------------------- measurements
class Gap:
    """The smallest gap between facing pore walls, on any deformed state.

    Wall nodes: the boundary faces whose normals are neither radial (the bore and the outer
    surface) nor axial (the plates), off the cut planes. A pair of wall nodes faces each other
    when their outward normals point at each other (n_i . n_j < -0.3, each toward the other);
    the wall nodes near a cut are paired with the images of those across it too (the wedge's
    half-turn, the sector's turn by 2 pi / n; the cuts' own faces are no walls). The
    signed gap of a pair is their separation along the reference direction between them."""

    def __init__(
        self,
        nodes: np.ndarray,
        tets: np.ndarray,
        cuts: dict,
        images: list,
        z_mid: float,
        reach: float,
        reference: np.ndarray | None = None,
    ):
        # what lies on a cut is decided on the perfect geometry (``reference``): the seeded
        # mode moves a cut's nodes off its plane, and a cut's faces are no walls
        ref = nodes if reference is None else reference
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
        planes = [np.array([-math.sin(a), math.cos(a), 0.0]) for a in cuts.values()]
        rc = (ref[F[:, 0]] + ref[F[:, 1]] + ref[F[:, 2]]) / 3.0
        for pn in planes:
            wall &= np.abs(rc @ pn) > 1e-6
        idx = F[wall].ravel()
        acc = np.zeros((len(nodes), 3))
        np.add.at(acc, idx, np.repeat(nrm[wall], 3, axis=0))
        self.nodes_idx = np.unique(idx)
        n = acc[self.nodes_idx]
        # a node on a cut sees the wall on one side of it only; the part is its mirror image
        # across the cut, so the wall's normal there lies in the cut's plane
        for pn in planes:
            on = np.abs(ref[self.nodes_idx] @ pn) < 1e-6
            n[on] -= np.outer(n[on] @ pn, pn)
        self.normals = n / np.linalg.norm(n, axis=1)[:, None]
        self.images, self.z_mid, self.reach = images, z_mid, reach
        X = nodes[self.nodes_idx]
        pts, nr, src, img = [X], [self.normals], [np.arange(len(X))], [np.full(len(X), -1)]
        for k, (ang, Q) in enumerate(images):
            pn = np.array([-math.sin(ang), math.cos(ang), 0.0])
            near = np.abs(X @ pn) < reach
            Xi, ni = self._image(X[near], Q), self.normals[near] @ Q.T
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

    def _image(self, X, Q):
        c = np.array([0.0, 0.0, self.z_mid])
        return (X - c) @ Q.T + c

    def __call__(self, x: np.ndarray) -> float:
        """The smallest signed gap (mm) in the deformed positions x (all nodes)."""
        if not len(self.i):
            return math.inf
        X = x[self.nodes_idx]
        pts = [X]
        for k, (_ang, Q) in enumerate(self.images):
            pts.append(self._image(X[self._src[self._img == k]], Q))
        P = np.vstack(pts)
        return float(np.min(np.einsum("ij,ij->i", P[self.j] - P[self.i], self.dirs)))


def ring_rotations(design: Design, X: np.ndarray, u: np.ndarray, half_turn: bool) -> list[float]:
    """Each horizontal ring's mean rotation about the axis (rad), bottom to top: the mean of
    u_phi / r over the nodes within 8 % of a pitch of the ring's height, over one period of
    the part (2 pi / n). The wedge is half a period; its other half is its half-turn image,
    which carries ring j to ring (layers - j) and turns u_phi to -u_phi (``half_turn``: the
    mean is then (rot_j - rot_(layers - j)) / 2, not the wedge's own, which is biased by how
    the rotation varies around the ring)."""
    x = X + u
    ang = np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(X[:, 1], X[:, 0])
    ang = (ang + math.pi) % (2 * math.pi) - math.pi
    p = design.pitch_z
    out = []
    for j in range(design.layers + 1):
        sel = np.abs(X[:, 2] - j * p) < 0.08 * p
        out.append(float(np.mean(ang[sel])) if sel.any() else math.nan)
    if half_turn:
        out = [0.5 * (r - m) for r, m in zip(out, out[::-1], strict=True)]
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
    congruence: Congruence | None = None  # T^T K T's map, one for every problem of the body

    def congruence_map(self, build: bool = False) -> Congruence:
        """T^T K T's map, made on first use and shared by every problem of the body and by
        the bodies made from its wedge (the same ties and plates, so the same T). Its map is
        built at the first tangent it turns (about 1 s on a one-layer wedge), or here with
        ``build`` (the tangent at rest has every tangent's pattern): before a fork, so that
        the forked process inherits it rather than building its own."""
        if self.congruence is None:
            self.congruence = Congruence(self.T)
        if build:
            self.congruence(self.hyper.tangent(np.zeros(self.X.size)))
        return self.congruence

    def problem(self, free_rotation: bool = False) -> Problem:
        return Problem(
            self.hyper,
            self.T,
            self.plates,
            self.wedge.top,
            free_rotation,
            _congruence=self.congruence_map(),
        )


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
        design,
        settings,
        w,
        X,
        hyper,
        T,
        plates,
        Gap(X, w.tets, w.cuts, w.images, w.z_mid, reach, w.nodes),
        amp,
    )


FREE_SEED_AT = 0.9  # of the linear onset: where the torque-free tangent's softest mode is taken


def free_seed(b: Body) -> tuple[Body, dict]:
    """The body for the torque-free compression: the same imperfection amplitude, but of the
    torque-free problem's own softest mode, the lowest eigenvector of the perfect part's
    tangent (the top free to turn, theta one more unknown) compressed to 0.9 of the linear
    onset. The clamped linear mode holds the top; seeded with it, the paper's design (coarse
    wedge) takes a branch whose twist peaks at 0.045 rad and turns back, while its own mode
    twists it on monotonically, 0.71 rad by delta = 0.03 (the experiment: 4.9 sqrt(delta -
    delta_b), 0.66 rad there). Returns (body, what was seeded, for the record); where the
    mode cannot be found, the clamped body and the reason."""
    import scipy.sparse.linalg as spla

    d, w = b.design, b.wedge
    perfect = body(d, replace(b.settings, imperfection=0.0), w)
    perfect.congruence = b.congruence_map()  # the same T: the same map
    pr = perfect.problem(True)
    at = FREE_SEED_AT * w.delta_b_linear
    try:
        rest = pr.rest()
        st = pr.solve(at * d.h0, 0.0, rest)
        f = perfect.hyper.force(st.u)
        A = pr.reduced_tangent(st.tangent, st.dz, st.theta, f).tocsc()  # what st.factor holds
        n = A.shape[0]
        inv = spla.LinearOperator((n, n), matvec=st.factor.solve, dtype=float)
        v0 = np.random.default_rng(0).standard_normal(n)  # the same mode every run
        mu, V = spla.eigsh(A, k=2, sigma=0.0, OPinv=inv, which="LM", v0=v0, tol=1e-8)
    except (FESolveError, spla.ArpackNoConvergence, ValueError) as exc:
        return b, {"mode": "the clamped linear mode (as the clamped compression)", "why": str(exc)}
    onset, onset_why = _free_onset(pr, rest, A, at)
    j = int(np.argmin(mu))
    turn = pr.plates.motion(st.dz, st.theta, 1)  # d u / d theta of the plates
    mode = _unit((pr.T @ V[:-1, j] + turn * V[-1, j]).reshape(-1, 3))
    seeded = body(d, b.settings, replace(w, mode=mode))
    seeded.congruence = b.congruence  # the same T: the same map
    return seeded, {
        "mode": "the perfect part's softest torque-free mode (its tangent's lowest eigenvector, "
        f"the top free to turn) at delta = {at:.4g}",
        "eigenvalue": float(mu[j]),
        "next_eigenvalue": float(np.max(mu)),
        "delta_b_linear": onset,
        **({"delta_b_linear_why": onset_why} if onset_why else {}),
    }


def _free_onset(pr, rest, A, at: float) -> tuple[float | None, str | None]:
    """The torque-free problem's own linear onset: where the perfect part's tangent on the
    unknowns (the top free to turn), taken linear in delta between rest (A0) and ``at`` (A,
    the secant of the pre-buckling path), turns singular: A0 phi = (at / delta) (A0 - A) phi,
    the largest at / delta. The clamped tier's onset holds the top; a short part twists far
    earlier with it free (the paper's pore, coarse wedge: one layer 0.0103 against 0.0291
    clamped, two layers 0.0074 against 0.0250, four 0.00556 against 0.00551; the twist fits
    of their torque-free runs: 0.0095, -, 0.00556). Returns (onset, None) or (None, why)."""
    import scipy.sparse.linalg as spla

    try:
        A0 = pr.reduced_tangent(rest.tangent, 0.0, 0.0, np.zeros(pr.hyper.asm.ndof)).tocsr()
        n = A0.shape[0]
        inv = spla.LinearOperator((n, n), matvec=rest.factor.solve, dtype=float)
        v0 = np.random.default_rng(1).standard_normal(n)
        mu = spla.eigsh(
            (A0 - A).tocsr(),
            k=1,
            M=A0,
            Minv=inv,
            which="LA",
            tol=1e-8,
            ncv=12,
            v0=v0,
            return_eigenvectors=False,
        )
    except (FESolveError, spla.ArpackNoConvergence, ValueError) as exc:
        return None, f"the torque-free linear onset was not found: {exc}"
    if not (mu[0] > 0 and math.isfinite(mu[0])):
        return None, "the perfect part's torque-free tangent does not soften with compression"
    return float(at / mu[0]), None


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
        "ring_rotation_rad": ring_rotations(d, b.X, st.u.reshape(-1, 3), b.wedge.domain == "wedge"),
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
        # torque-free, a step Newton cannot finish goes to arc length (failed, below): three
        # fresh tangents without progress are enough to know
        return pr.solve(delta * h0, prev.theta, prev, patience=PATIENCE if free_rotation else None)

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

    def failed(states, exc):
        # torque-free: a step at a fixed gap that Newton cannot finish is, before contact, a
        # step into the buckled branch, where the twist runs ahead; arc length takes over
        # from the last two states rather than cutting the step again and again
        if free_rotation and len(states) >= 2:
            why["arc_from"] = states[-1].dz / h0
            why["arc_after"] = str(exc)
            return True
        return False

    states, steps = follow(
        pr,
        targets,
        at,
        rest,
        first=s.first_step,
        largest=s.largest_step,
        on_state=seen,
        stop=stop,
        on_failure=failed,
    )
    if "arc_from" in why and "touched" not in why["reason"]:
        _arc(pr, states[-2], states[-1], w, h0, s, steps, seen, touched, why.get("arc_after"))
    why["initial_gap_mm"] = g0
    return records, steps, kept, why, pr.stats


ARC_FROM = 1.0  # the twist's plate displacement over the compression's, per step
ARC_MIN = 1e-3  # of the first arc step: below this the path gives up
STRAIN_BACKOFF = 2  # after a failed strain try, the next waits this many times as long
# past the onset a strain step grows after up to this many fresh tangents (an arc step, as
# follow's, after 2): there every step takes 3-5 whatever its length (0.0004-0.01 of
# strain), so a longer one costs no more
STRAIN_EASY = 4


def _failed(control: float, exc: FESolveError, then: str) -> Step:
    """A failed try's record: its solver's last iterations and residual, and what came next."""
    return Step(
        control,
        False,
        getattr(exc, "iterations", MAX_ITER),
        getattr(exc, "residual", None),
        None,
        f"{exc}; {then}",
    )


def _arc(pr, before, prev, w, h0, s, steps, seen, touched, failure=None):
    """Arc length from ``prev`` (on in steps that adapt as follow's do) to delta_max or the
    walls' contact; the last step lands on delta_max exactly (by strain control).
    ``failure``: strain control's failed try that handed the path on, if one did.

    Strain control takes the path back where it converges. Arc length is needed where the
    twist runs away with the compression (the onset, where the tangent at a fixed gap is
    singular along the twist); past it the twist grows as sqrt(delta - delta_b), the state
    at a fixed gap with the top free is again a minimum of the energy, and Newton descending
    the energy converges where the arc's corrector, whose line search can only watch the
    residual's norm, crawls at 1/32-1/4 of its steps (the paper's coarse design, its
    torque-free compression to contact alone: 396 factorisations by arc length, 363 so; the
    whole coarse run, one after the other, 447 s before strain control came back and 361 s with
    its first rule, which counted only easy arc steps toward the wait). So after an arc step
    the next step is first tried at a fixed gap (the compression of the last step, grown by
    GROW after one of up to STRAIN_EASY fresh tangents, up to the largest step); a try that
    fails hands that step back to arc length and the next try waits for twice as many arc
    steps as the last (once strain control has converged again, one). Counting only easy arc
    steps had left the paper's coarse path to arc length from delta 0.057 to contact, its
    arc steps there all hard: 384 factorisations against 363 (485 s against 462 s, one after
    the other)."""
    end = s.delta_max * h0
    cap = s.largest_step * h0
    ds = float(np.hypot(prev.dz - before.dz, w * (prev.theta - before.theta)))
    ddz = prev.dz - before.dz  # strain control's next step
    wait, backoff, by_strain = 1, 1, False  # arc steps before the next strain try
    why = (
        f"strain control failed beyond it ({failure})"
        if failure
        else "the twist runs ahead of the compression (past the onset)"
    )
    first, note = (
        ds,
        (
            f"from delta = {prev.dz / h0:.5g} {why}: arc length in the plates' (gap, twist) "
            "takes over from strain control"
        ),
    )
    while prev.dz < end - 1e-12:
        st = None
        if wait <= 0 and ddz > 0.0:  # (an arc step that went back in the gap: not yet)
            nxt = min(prev.dz + ddz, end)
            try:
                st = pr.solve(nxt, prev.theta, prev, patience=PATIENCE, watch_iterates=False)
            except FESolveError as exc:
                steps.append(_failed(nxt / h0, exc, "arc length takes the step"))
                backoff *= STRAIN_BACKOFF
                wait = backoff
            else:
                if not by_strain:
                    note = (
                        "strain control takes the path back from arc length (the twist "
                        "follows the compression again; the top free to turn)"
                    )
                by_strain, backoff = True, 1
        if st is None:
            try:
                st = pr.solve_arc(prev, before, ds, w)
                if st.dz > end:  # past the end: land on it by strain control, a small step back
                    try:
                        st = pr.solve(end, st.theta, st, watch_iterates=False)
                    except FESolveError:
                        st = pr.solve(end, prev.theta, prev, watch_iterates=False)
            except FESolveError as exc:
                steps.append(_failed(prev.dz / h0, exc, "arc step cut"))
                ds *= CUT
                if ds < ARC_MIN * first:
                    raise FESolveError(
                        f"the arc-length path stopped at delta = {prev.dz / h0:.6g}: {exc}"
                    ) from exc
                continue
            if by_strain:
                note, by_strain = "arc length takes the path again", False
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
        easy = st.refreshes <= 2 and st.iterations <= 12
        if by_strain:
            grow = st.refreshes <= STRAIN_EASY and st.iterations <= 12
            ddz = min(ddz * GROW, cap) if grow else ddz
            ds = min(float(np.hypot(prev.dz - before.dz, w * (prev.theta - before.theta))), cap)
        else:
            ddz = prev.dz - before.dz
            wait -= 1  # hard arc steps count too: there strain control is worth a try most
            if easy:
                ds = min(ds * GROW, cap)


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
    F_n = a phi + b phi^2 and tau = c phi + e phi^2 over the recorded angles, both taken
    from the pre-compressed state at phi = 0 (a: the linear coupling a chiral, buckled state
    has; G_n from b, G_s from c). A buckled state clamped at its gap already carries a
    torque there, the compression's own twist held by the plates (0.028 N mm at delta = 0.06
    on the paper's default wedge), which is not the twist's: fitted through the origin with
    it, c came out 2.8x the torque's slope there."""
    d = design
    J, h = d.polar_moment, d.h0 * (1.0 - delta)
    Y = settings.material.youngs
    phi = np.array([r["phi_rad"] for r in records])
    Fn = np.array([r["force_N"] for r in records]) - records[0]["force_N"]
    tau = np.array([r["torque_N_mm"] for r in records]) - records[0]["torque_N_mm"]
    A = np.column_stack([phi, phi**2])
    (a1, b2), *_ = np.linalg.lstsq(A, Fn, rcond=None)
    (c1, _e2), *_ = np.linalg.lstsq(A, tau, rcond=None)
    return {
        "delta": delta,
        "G_n_over_Y": float(b2 * h**2 / J / Y),
        "G_s_over_Y": float(c1 * h / J / Y),
        "F_n_linear_N_per_rad": float(a1),
        "torque_at_rest_N_mm": float(records[0]["torque_N_mm"]),
    }
