"""Closure tests: the exact hull test, the fast two-contact antipodal test, form closure.

* :func:`force_closure` — the origin strictly inside the hull of the primitive wrenches (tolerance
  :data:`dexgen.mechanics.hull.FC_TOL`, relative to the largest wrench).
* :func:`antipodal_closure` — Nguyen's test for two contacts: the line between the contacts lies
  strictly inside both friction cones. It is exact for planar hard fingers and for spatial soft
  fingers with a positive torsional coefficient (two spatial hard fingers are never in force
  closure: nothing resists a torque about the line between them).
* :func:`form_closure` — first-order form closure of frictionless contacts: the normal wrenches
  positively span the wrench space (rank D and a strictly positive null combination, by LP).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from dexgen.mechanics.contacts import ContactModel, as_batch, primitive_wrenches, tangent_basis
from dexgen.mechanics.hull import epsilon_reference


def force_closure(contact_wrenches: np.ndarray, power: str = "sum") -> np.ndarray:
    """Exact hull test. contact_wrenches : (B, n, k, D) or (n, k, D). Returns (B,) bool or bool."""
    cw = np.asarray(contact_wrenches, dtype=np.float64)
    if cw.ndim == 3:
        return bool(epsilon_reference(cw, power)[1])
    return np.array([epsilon_reference(g, power)[1] for g in cw], dtype=bool)


def antipodal_closure(
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray | float,
    num_cone_faces: int | None = None,
) -> np.ndarray:
    """Fast two-contact force-closure test, vectorised.

    points, normals : (B, 2, d) or (2, d), inward unit normals.
    mu : scalar or (B,).
    num_cone_faces : test against the linearised m-face pyramid (the same cone the hull test uses)
        instead of the circular cone; spatial grasps only.
    Returns (B,) bool (or bool): whether the axis between the contacts lies strictly inside both
    cones. For planar grasps the cone is the 2-edge one, for which both versions agree.
    """
    p, nr, single = as_batch(points, normals)
    if p.shape[1] != 2:
        raise ValueError(f"the antipodal test takes exactly 2 contacts, got {p.shape[1]}")
    mu_b = np.broadcast_to(np.asarray(mu, dtype=np.float64), (p.shape[0],))
    axis = p[:, 1] - p[:, 0]
    length = np.linalg.norm(axis, axis=-1)
    ok = length > 0
    u = axis / np.where(ok, length, 1.0)[:, None]
    dirs = np.stack([u, -u], axis=1)  # from contact i towards the other contact
    cos_n = np.einsum("bid,bid->bi", dirs, nr)
    if num_cone_faces is None or p.shape[-1] == 2:
        tan_sq = np.clip(1.0 - cos_n**2, 0.0, None)
        inside = (cos_n > 0) & (tan_sq < (mu_b[:, None] * cos_n) ** 2)
    else:
        t1, t2 = tangent_basis(nr)
        a = np.einsum("bid,bid->bi", dirs, t1) / np.where(cos_n > 0, cos_n, 1.0)
        b = np.einsum("bid,bid->bi", dirs, t2) / np.where(cos_n > 0, cos_n, 1.0)
        m = num_cone_faces
        phi = 2.0 * np.pi * (np.arange(m) + 0.5) / m
        support = a[..., None] * np.cos(phi) + b[..., None] * np.sin(phi)
        apothem = mu_b[:, None, None] * np.cos(np.pi / m)
        inside = (cos_n > 0) & np.all(support < apothem, axis=-1)
    res = ok & inside.all(axis=1)
    return bool(res[0]) if single else res


def form_closure(points: np.ndarray, normals: np.ndarray, torque_origin=None) -> np.ndarray:
    """First-order form closure of frictionless contacts.

    points, normals : (B, n, d) or (n, d). True when the normal wrenches positively span R^D: the
    grasp matrix has rank D and some strictly positive contact forces sum to zero (an LP with
    forces >= 1). Returns (B,) bool or bool.
    """
    p, nr, single = as_batch(points, normals)
    w = primitive_wrenches(p, nr, 0.0, ContactModel("frictionless"), torque_origin)[:, :, 0, :]
    out = np.zeros(len(w), dtype=bool)
    for b, wb in enumerate(w):
        g = wb.T  # (D, n)
        dim, n = g.shape
        if n <= dim or np.linalg.matrix_rank(g) < dim:
            continue
        res = linprog(np.zeros(n), A_eq=g, b_eq=np.zeros(dim), bounds=[(1.0, None)] * n,
                      method="highs")
        out[b] = res.status == 0
    return bool(out[0]) if single else out
