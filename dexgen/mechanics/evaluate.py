"""Every applicable quality measure for a list of grasps given as JSON-like dicts.

This is the engine of ``dexgen quality``. A grasp is either given by its contacts::

    {"points": [[x, y(, z)], ...], "normals": [...] (inward, unit), "mu": 0.5,
     "num_cone_faces": 8, "soft_fingers": false, "finger_radius": 0.01, "torsion": null,
     "dexnet": false, "torque_origin": [0, 0(, 0)], "torque_scaling": 1.0, "power": "sum"}

(``mu`` = 0 means frictionless point contacts; soft fingers take ``torsion`` = gamma, by default
``2/3 mu r``, the uniform-pressure disc of the finger radius r) or by its primitive wrenches::

    {"wrenches": [[...], ...], "groups": [contact index per wrench], "power": "sum" | "each"}

Optional task inputs: ``"w_ext"`` (Q_MNF), ``"task_ellipsoid"`` (Q_TOM), ``"hand_jacobian"``
(Q_DSC, Q_VME, Q_UOT), ``"joint_angles"`` with ``"joint_mid"`` and optionally
``"joint_min"``/``"joint_max"`` (Q_PFJ), ``"palm_normal"`` with ``"principal_axis"`` (Q_O),
``"center_of_mass"`` (Q_DCC; default the torque origin).

Grasps that share their shape and scalar parameters are evaluated together: the grasp-matrix
measures are batched, hulls are computed once per grasp (in a process pool for large inputs).
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from dexgen.common.workers import process_pool
from dexgen.mechanics.closure import antipodal_closure
from dexgen.mechanics.contacts import ContactModel, grasp_matrix, primitive_wrenches
from dexgen.mechanics.hull import affine_ranks, hull_measures, wrench_space_points

from . import measures as M

CONTACT_KEYS = {
    "points", "normals", "mu", "num_cone_faces", "soft_fingers", "finger_radius", "torsion",
    "dexnet", "torque_origin", "torque_scaling", "power",
}
WRENCH_KEYS = {"wrenches", "groups", "power"}
TASK_KEYS = {
    "w_ext", "task_ellipsoid", "hand_jacobian", "joint_angles", "joint_mid", "joint_min",
    "joint_max", "palm_normal", "principal_axis", "center_of_mass",
}
UNIT_TOL = 1e-6
PARALLEL_MIN = 4000
#: Limits that keep the mechanics in what double precision and qhull survive, and the cost
#: bounded: coordinates and wrench components (and every other array entry) in metres or
#: newtons, friction, cone faces, and the primitive wrenches of one grasp (contacts x faces,
#: + 2 each for soft fingers), whose exact 6-D hull costs seconds at this size.
MAX_ABS = 1e6
MAX_MU = 100.0
MAX_CONE_FACES = 64
MAX_PRIMITIVES = 1024


class GraspInputError(ValueError):
    """A grasp of the input is malformed; the message names its index and field."""

    def __init__(self, index: int, fieldname: str, message: str) -> None:
        super().__init__(f"grasp {index}: field '{fieldname}': {message}")
        self.index, self.field = index, fieldname


@dataclass
class Grasp:
    """One validated grasp. Exactly one of ``points`` or ``wrenches`` is set."""

    index: int
    power: str = "sum"
    points: np.ndarray | None = None
    normals: np.ndarray | None = None
    mu: float = 0.0
    model: ContactModel | None = None
    torque_origin: np.ndarray | None = None
    torque_scaling: float = 1.0
    wrenches: np.ndarray | None = None
    groups: np.ndarray | None = None
    task: dict = field(default_factory=dict)


def _has_bool(v) -> bool:
    """Whether a nested list holds a JSON boolean (``true`` would read as 1.0)."""
    if isinstance(v, bool):
        return True
    return isinstance(v, list) and any(_has_bool(x) for x in v)


def _array(i: int, d: dict, key: str, shape: tuple, dtype=float) -> np.ndarray:
    """``d[key]`` as a finite array of ``shape`` (None entries match any size), its entries at
    most ``MAX_ABS`` in magnitude."""
    if key not in d:
        raise GraspInputError(i, key, "missing")
    if _has_bool(d[key]):
        raise GraspInputError(i, key, "holds true/false where numbers are expected")
    try:
        a = np.asarray(d[key], dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise GraspInputError(i, key, f"not a numeric array ({exc})") from None
    if a.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, a.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise GraspInputError(i, key, f"expected shape {want}, got {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise GraspInputError(i, key, "contains NaN or infinite values")
    if a.size and float(np.abs(a).max()) > MAX_ABS:
        raise GraspInputError(i, key, f"an entry of magnitude {float(np.abs(a).max()):.3g} is "
                              f"beyond the limit {MAX_ABS:g} (use metres and newtons)")
    return a


def _number(i: int, d: dict, key: str, default=None, minimum: float | None = None) -> float:
    if key not in d or d[key] is None:
        if default is None:
            raise GraspInputError(i, key, "missing")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise GraspInputError(i, key, f"expected a finite number, got {v!r}")
    if minimum is not None and v < minimum:
        raise GraspInputError(i, key, f"must be >= {minimum}, got {v}")
    return float(v)


def _flag(i: int, d: dict, key: str) -> bool:
    v = d.get(key, False)
    if not isinstance(v, (bool, int)) or v not in (0, 1, True, False):
        raise GraspInputError(i, key, f"expected true or false, got {v!r}")
    return bool(v)


def parse_grasp(i: int, d) -> Grasp:
    """Validate one grasp dict (index ``i`` for messages) into a :class:`Grasp`."""
    if not isinstance(d, dict):
        raise GraspInputError(i, "<grasp>", f"expected an object, got {type(d).__name__}")
    by_wrench = "wrenches" in d
    allowed = (WRENCH_KEYS if by_wrench else CONTACT_KEYS) | TASK_KEYS
    for key in d:
        if key not in allowed:
            where = " for a wrench grasp" if by_wrench else ""
            raise GraspInputError(i, key, "unknown key" + where)
    power = d.get("power", "sum")
    if power not in ("sum", "each"):
        raise GraspInputError(i, "power", f"expected 'sum' or 'each', got {power!r}")
    g = Grasp(index=i, power=power)
    if by_wrench:
        w = _array(i, d, "wrenches", (None, None))
        if w.shape[1] not in (3, 6) or w.shape[0] < 1:
            raise GraspInputError(i, "wrenches", f"expected shape (k, 3) or (k, 6), got {w.shape}")
        if w.shape[0] > MAX_PRIMITIVES:
            raise GraspInputError(i, "wrenches", f"{w.shape[0]} wrenches, beyond the limit "
                                  f"{MAX_PRIMITIVES}")
        g.wrenches = w
        if "groups" in d:
            grp = _array(i, d, "groups", (w.shape[0],), dtype=float)
            if np.any(grp < 0) or np.any(grp != np.round(grp)):
                raise GraspInputError(i, "groups", "expected non-negative integer contact indices")
            g.groups = grp.astype(int)
        elif power == "each":
            raise GraspInputError(i, "groups", "missing (needed for power 'each')")
    else:
        for key in ("points", "normals", "mu"):
            if key not in d:
                raise GraspInputError(i, key, "missing")
        p = _array(i, d, "points", (None, None))
        if p.shape[1] not in (2, 3) or p.shape[0] < 1:
            raise GraspInputError(i, "points", f"expected shape (n, 2) or (n, 3), got {p.shape}")
        nr = _array(i, d, "normals", p.shape)
        norms = np.linalg.norm(nr, axis=1)
        if np.any(np.abs(norms - 1.0) > UNIT_TOL):
            k = int(np.argmax(np.abs(norms - 1.0)))
            raise GraspInputError(i, "normals", f"normal {k} is not unit (norm {norms[k]:.6g})")
        dim = p.shape[1]
        mu = _number(i, d, "mu", minimum=0.0)
        if mu > MAX_MU:
            raise GraspInputError(i, "mu", f"must be <= {MAX_MU:g}, got {mu:g}")
        soft = _flag(i, d, "soft_fingers")
        if soft and dim == 2:
            raise GraspInputError(i, "soft_fingers", "soft fingers need spatial (3-D) contacts")
        faces = _number(i, d, "num_cone_faces", 8, minimum=2)
        if faces != int(faces) or faces > MAX_CONE_FACES:
            raise GraspInputError(i, "num_cone_faces", f"expected an integer from 2 to "
                                  f"{MAX_CONE_FACES}, got {faces:g}")
        primitives = p.shape[0] * (int(faces) + (2 if soft else 0))
        if primitives > MAX_PRIMITIVES:
            raise GraspInputError(i, "points", f"{p.shape[0]} contacts x {int(faces)} cone "
                                  f"faces{' (+2, soft)' if soft else ''} = {primitives} "
                                  f"primitive wrenches, beyond the limit {MAX_PRIMITIVES}")
        radius = _number(i, d, "finger_radius", 0.01, minimum=0.0)
        torsion = _number(i, d, "torsion", 2.0 / 3.0 * mu * radius, minimum=0.0)
        kind = "frictionless" if mu == 0 and not soft else ("soft" if soft else "hard")
        g.model = ContactModel(kind, int(faces), torsion, _flag(i, d, "dexnet"), radius)
        g.points, g.normals, g.mu = p, nr, mu
        g.torque_origin = (_array(i, d, "torque_origin", (dim,)) if "torque_origin" in d
                           else np.zeros(dim))
        g.torque_scaling = _number(i, d, "torque_scaling", 1.0)
        if not 1.0 / MAX_ABS <= g.torque_scaling <= MAX_ABS:
            raise GraspInputError(i, "torque_scaling", f"must be in [{1 / MAX_ABS:g}, "
                                  f"{MAX_ABS:g}], got {g.torque_scaling:g}")
    dim_w = g.wrenches.shape[1] if by_wrench else (3 if g.points.shape[1] == 2 else 6)
    for key in ("w_ext", "palm_normal", "principal_axis", "center_of_mass"):
        if key in d:
            n_expect = {"w_ext": dim_w, "center_of_mass": dim_w // 3 + 1}.get(key, 3)
            g.task[key] = _array(i, d, key, (n_expect,))
    if "task_ellipsoid" in d:
        ndim = np.ndim(d["task_ellipsoid"])
        shape = (dim_w,) if ndim == 1 else (dim_w, dim_w)
        g.task["task_ellipsoid"] = _array(i, d, "task_ellipsoid", shape)
    if "hand_jacobian" in d:
        jh = _array(i, d, "hand_jacobian", (None, None))
        if by_wrench:
            raise GraspInputError(i, "hand_jacobian", "needs a contact grasp (points), not "
                                  "wrenches")
        rows = g.points.shape[0] * _contact_dofs(g.model, g.points.shape[1])
        if jh.shape[0] != rows or jh.shape[1] < 1:
            raise GraspInputError(i, "hand_jacobian", f"expected {rows} rows (contacts x the "
                                  f"contact's {rows // g.points.shape[0]} transmitted "
                                  f"components) and >= 1 joint column, got shape {jh.shape}")
        g.task["hand_jacobian"] = jh
    if "joint_angles" in d:
        th = _array(i, d, "joint_angles", (None,))
        g.task["joint_angles"] = th
        g.task["joint_mid"] = _array(i, d, "joint_mid", th.shape)
        for key in ("joint_min", "joint_max"):
            if key in d:
                g.task[key] = _array(i, d, key, th.shape)
    return g


def _contact_dofs(model: ContactModel, dim: int) -> int:
    """The components one contact transmits (the rows of the hand Jacobian per contact)."""
    if model.kind == "frictionless":
        return 1
    if dim == 2:
        return 2
    return 4 if model.kind == "soft" else 3


def parse_grasps(data) -> list[Grasp]:
    """Validate one grasp dict or a list of them. Raises :class:`GraspInputError`."""
    items = data if isinstance(data, list) else [data]
    return [parse_grasp(i, d) for i, d in enumerate(items)]


def _hull_job(args: tuple[list[np.ndarray], list[bool]]) -> list[tuple[float, bool, float]]:
    points_list, full = args
    return [hull_measures(p, True) if f else (0.0, False, 0.0) for p, f in zip(points_list, full)]


def _hulls(points_list: list[np.ndarray], workers: int) -> list[tuple[float, bool, float]]:
    """Epsilon, closure and volume of every point set; rank tests batched, hulls in a pool."""
    full = [False] * len(points_list)
    by_shape: dict[tuple, list[int]] = defaultdict(list)
    for j, p in enumerate(points_list):
        by_shape[p.shape].append(j)
    for shape, ids in by_shape.items():
        if shape[0] <= shape[1]:
            continue
        ranks = affine_ranks(np.stack([points_list[j] for j in ids]))
        for j, r in zip(ids, ranks):
            full[j] = bool(r == shape[1]) and bool(np.all(np.isfinite(points_list[j])))
    if workers <= 1 or len(points_list) < PARALLEL_MIN:
        return _hull_job((points_list, full))
    step = 2000
    chunks = [(points_list[k:k + step], full[k:k + step]) for k in range(0, len(full), step)]
    with process_pool(workers) as pool:
        return [r for part in pool.map(_hull_job, chunks) for r in part]


def _group_key(g: Grasp) -> tuple:
    if g.wrenches is not None:
        return ("w", g.wrenches.shape, g.power)
    m = g.model
    return ("c", g.points.shape, m.kind, m.num_cone_faces, m.torsion, m.dexnet,
            m.finger_radius, g.torque_scaling, g.power)


def _task_measures(g: Grasp, space: np.ndarray, cw: np.ndarray | None, gmat: np.ndarray,
                   normal_forces: np.ndarray | None) -> dict:
    out: dict = {}
    t = g.task
    if "w_ext" in t and cw is not None:
        out["mnf"] = M.q_mnf(cw, normal_forces, t["w_ext"])
    if "task_ellipsoid" in t:
        out["tom"] = M.q_tom(space, t["task_ellipsoid"])
    if "hand_jacobian" in t:
        h = M.hand_object_jacobian(gmat, t["hand_jacobian"])
        out.update(dsc=M.q_dsc(h), vme=M.q_vme(h), uot=M.q_uot(h))
    if "joint_angles" in t:
        out["pfj"] = M.q_pfj(t["joint_angles"], t["joint_mid"], t.get("joint_min"),
                             t.get("joint_max"))
    if "palm_normal" in t and "principal_axis" in t:
        out["orthogonality"] = M.q_orthogonality(t["palm_normal"], t["principal_axis"])
    return out


def _evaluate_group(grasps: list[Grasp], workers: int) -> list[dict]:
    first = grasps[0]
    results: list[dict] = [{} for _ in grasps]
    if first.wrenches is not None:
        spaces = []
        for g in grasps:
            if g.power == "each":
                ids = np.unique(g.groups)
                sets = [g.wrenches[g.groups == c] for c in ids]
                k = max(len(s) for s in sets)
                padded = np.stack([np.vstack([s, np.repeat(s[-1:], k - len(s), 0)]) for s in sets])
                spaces.append(wrench_space_points(padded, "each"))
            else:
                spaces.append(g.wrenches)
        gm = np.stack([g.wrenches.T for g in grasps])
        cws = [None] * len(grasps)
        nfs = [None] * len(grasps)
        force_dim = first.wrenches.shape[1] // 2 if first.wrenches.shape[1] == 6 else 2
    else:
        dim = first.points.shape[1]
        force_dim = dim
        pts = np.stack([g.points for g in grasps])
        nrm = np.stack([g.normals for g in grasps])
        mus = np.array([g.mu for g in grasps])
        origins = np.stack([g.torque_origin for g in grasps])
        cw_all = primitive_wrenches(pts, nrm, mus, first.model, origins, first.torque_scaling)
        gm = grasp_matrix(pts, nrm, first.model, origins, first.torque_scaling)
        cws = list(cw_all)
        forces = cw_all[..., :dim]
        nfs = list(np.einsum("bnkd,bnd->bnk", forces, nrm))
        spaces = [wrench_space_points(c, first.power) for c in cws]
        ncon = pts.shape[1]
        kind = first.model.kind
        if ncon == 2 and kind != "frictionless" and (dim == 2 or kind == "soft"):
            faces = None if dim == 2 else first.model.num_cone_faces
            anti = antipodal_closure(pts, nrm, mus, faces)
            if dim == 3 and first.model.torsion == 0 and not first.model.dexnet:
                anti[:] = False
            for r, a in zip(results, anti):
                r["antipodal"] = bool(a)
        if first.model.kind == "frictionless":
            # First-order form closure of frictionless contacts is the frictionless hull test
            # (the normal wrenches positively span R^D): filled in from the hull below.
            for r in results:
                r["form_closure"] = None
        if ncon >= 3:
            com = np.stack([g.task.get("center_of_mass", g.torque_origin) for g in grasps])
            sgp, agp, dcc = M.q_sgp(pts), M.q_agp(pts), M.q_dcc(pts, com)
            for j, r in enumerate(results):
                r.update(sgp=float(sgp[j]), agp=float(agp[j]), dcc=float(dcc[j]))
    msv, vew, gii = M.q_msv(gm), M.q_vew(gm), M.q_gii(gm)
    hulls = _hulls(spaces, workers)
    if len({s.shape for s in spaces}) == 1:
        qf, qt = M.q_decoupled(np.stack(spaces), force_dim)
    else:
        qf, qt = map(np.array, zip(*(M.q_decoupled(s, force_dim) for s in spaces)))
    for j, (g, r) in enumerate(zip(grasps, results)):
        eps, fc, vol = hulls[j]
        base = {"force_closure": bool(fc), "epsilon": eps, "volume": vol, "msv": float(msv[j]),
                "vew": float(vew[j]), "gii": float(gii[j]), "q_f": float(qf[j]),
                "q_tau": float(qt[j])}
        if "form_closure" in r:
            r["form_closure"] = bool(fc)
        base.update(r)
        base.update(_task_measures(g, spaces[j], cws[j], gm[j], nfs[j]))
        results[j] = base
    return results


def evaluate_grasps(grasps: list[Grasp], workers: int | None = None) -> list[dict]:
    """All applicable measures of every grasp, as dicts in input order."""
    workers = os.cpu_count() or 1 if workers is None else workers
    groups: dict[tuple, list[Grasp]] = defaultdict(list)
    for g in grasps:
        groups[_group_key(g)].append(g)
    out: list[dict | None] = [None] * len(grasps)
    for members in groups.values():
        for g, res in zip(members, _evaluate_group(members, workers)):
            out[g.index] = res
    return out  # type: ignore[return-value]
