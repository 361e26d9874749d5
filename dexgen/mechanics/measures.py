"""Grasp quality measures of the Roa & Suarez review beyond the epsilon of :mod:`.hull`.

Groups (section numbers of the review):

* 3.1, from the grasp matrix G: :func:`q_msv`, :func:`q_vew`, :func:`q_gii` (batched).
* 3.2, geometric: :func:`q_sgp`, :func:`q_agp`, :func:`q_dcc`, :func:`q_orthogonality`.
* 3.3, with force limits: :func:`q_decoupled` (Q_f, Q_tau), :func:`q_mnf` (LP), :func:`q_tom`;
  Q_LRW (epsilon) and Q_VOP (volume) are in :mod:`.hull`.
* 4.1, hand configuration, for a given hand Jacobian: :func:`hand_object_jacobian`,
  :func:`q_dsc`, :func:`q_vme`, :func:`q_uot`, :func:`q_pfj`, :func:`q_sfp`.

Note on Q_VEW: the review defines sqrt(det(G G^T)) (Eq. 9) but its Table 1 prints det(G G^T);
:func:`q_vew` returns the definition and takes ``squared=True`` for the table's convention.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from dexgen.mechanics.hull import FC_TOL, ball_in_hull_batch, convex_hull, facet_distances


def singular_values(g: np.ndarray) -> np.ndarray:
    """Singular values of G : (..., D, c), descending, (..., min(D, c))."""
    return np.linalg.svd(np.asarray(g, dtype=np.float64), compute_uv=False)


def q_msv(g: np.ndarray) -> np.ndarray:
    """Q_MSV = sigma_min(G) (Eq. 8); 0 when G has fewer columns than rows. G : (..., D, c)."""
    g = np.asarray(g, dtype=np.float64)
    sv = singular_values(g)
    return sv[..., -1] if g.shape[-1] >= g.shape[-2] else np.zeros(g.shape[:-2])


def q_vew(g: np.ndarray, squared: bool = False) -> np.ndarray:
    """Q_VEW = sqrt(det(G G^T)) = prod sigma_i (Eq. 9); ``squared`` gives det(G G^T)."""
    g = np.asarray(g, dtype=np.float64)
    det = np.clip(np.linalg.det(g @ np.swapaxes(g, -1, -2)), 0.0, None)
    return det if squared else np.sqrt(det)


def q_gii(g: np.ndarray) -> np.ndarray:
    """Q_GII = sigma_min / sigma_max (Eq. 10), in [0, 1]. G : (..., D, c)."""
    g = np.asarray(g, dtype=np.float64)
    sv = singular_values(g)
    smin = sv[..., -1] if g.shape[-1] >= g.shape[-2] else np.zeros(g.shape[:-2])
    smax = sv[..., 0]
    return np.where(smax > 0, smin / np.where(smax > 0, smax, 1.0), 0.0)


def _planar_coords(points: np.ndarray) -> np.ndarray:
    """Contact points (B, n, d) in 2-D coordinates (B, n, 2): as they are (d = 2) or projected onto
    their best-fit plane (d = 3)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1] == 2:
        return pts
    centred = pts - pts.mean(axis=-2, keepdims=True)
    _, _, vt = np.linalg.svd(centred)
    return centred @ np.swapaxes(vt[..., :2, :], -1, -2)


def _polygons(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contacts (B, n, d) ordered by angle about their centroid (star-shaped polygons).

    Returns the ordered 2-D vertices (B, n, 2), the polygon areas (B,) and each polygon's scale
    (B,), its largest coordinate extent.
    """
    xy = _planar_coords(points)
    rel = xy - xy.mean(axis=-2, keepdims=True)
    order = np.argsort(np.arctan2(rel[..., 1], rel[..., 0]), axis=-1, kind="stable")
    poly = np.take_along_axis(xy, order[..., None], axis=-2)
    x, y = poly[..., 0], poly[..., 1]
    xn, yn = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    area = 0.5 * np.abs(np.sum(x * yn - y * xn, axis=-1))
    scale = np.max(np.ptp(poly, axis=-2), axis=-1)
    return poly, area, scale


def _batch(points: np.ndarray) -> tuple[np.ndarray, bool]:
    pts = np.asarray(points, dtype=np.float64)
    return (pts[None], True) if pts.ndim == 2 else (pts, False)


def q_sgp(points: np.ndarray):
    """Q_SGP (Eq. 11): deviation of the grasp polygon's internal angles from the regular polygon's.

    points : (n, d) or (B, n, d), n >= 3; the polygon joins the contacts in order of their angle
    about the centroid. 0 for a regular polygon; 1, the review's theta_max normalisation, for a
    polygon degenerated into a line (zero area) or with coincident contacts.
    Returns a float or (B,).
    """
    pts, single = _batch(points)
    n = pts.shape[-2]
    if n < 3:
        raise ValueError(f"Q_SGP needs at least 3 contacts, got {n}")
    poly, area, scale = _polygons(pts)
    theta_bar = 180.0 * (n - 2) / n
    theta_max = (n - 2) * (180.0 - theta_bar) + 2.0 * theta_bar
    prev = np.roll(poly, 1, axis=-2) - poly
    nxt = np.roll(poly, -1, axis=-2) - poly
    # Counter-clockwise order: the internal angle turns from the next edge to the previous one.
    cross = nxt[..., 0] * prev[..., 1] - nxt[..., 1] * prev[..., 0]
    dot = np.sum(nxt * prev, axis=-1)
    theta = np.degrees(np.mod(np.arctan2(cross, dot), 2.0 * np.pi))
    q = np.sum(np.abs(theta - theta_bar), axis=-1) / theta_max
    short = np.min(np.linalg.norm(prev, axis=-1), axis=-1)
    degenerate = (scale == 0) | (area <= 1e-12 * scale**2) | (short <= 1e-12 * scale)
    q = np.where(degenerate, 1.0, q)
    return float(q[0]) if single else q


def q_agp(points: np.ndarray):
    """Q_AGP (Eqs. 12-13): area of the convex hull of the contacts, projected onto their best-fit
    plane for spatial grasps. points : (n, d) or (B, n, d). Returns a float or (B,).

    Batched: the angle-ordered polygon is the hull when it turns left everywhere; the others go
    through qhull.
    """
    pts, single = _batch(points)
    if pts.shape[-2] < 3:
        q = np.zeros(len(pts))
        return float(q[0]) if single else q
    poly, area, scale = _polygons(pts)
    prev = np.roll(poly, 1, axis=-2) - poly
    nxt = np.roll(poly, -1, axis=-2) - poly
    cross = nxt[..., 0] * prev[..., 1] - nxt[..., 1] * prev[..., 0]
    convex = np.all(cross >= -1e-12 * np.maximum(scale, 1e-300)[:, None] ** 2, axis=-1)
    q = area.copy()
    for b in np.flatnonzero(~convex):
        hull = convex_hull(poly[b])
        q[b] = 0.0 if hull is None else float(hull.volume)
    return float(q[0]) if single else q


def q_dcc(points: np.ndarray, center_of_mass: np.ndarray):
    """Q_DCC (Eq. 14): distance from the centroid of the contacts (the mean of the contact points)
    to the centre of mass. points : (n, d) or (B, n, d); center_of_mass : (d,) or (B, d)."""
    pts, single = _batch(points)
    com = np.asarray(center_of_mass, dtype=np.float64)
    q = np.linalg.norm(pts.mean(axis=-2) - com, axis=-1)
    return float(q[0]) if single else q


def q_orthogonality(palm_normal: np.ndarray, principal_axis: np.ndarray) -> float:
    """Q_O (Eq. 15): how far the palm normal is from parallel or perpendicular to the object's
    principal axis of inertia, in [0, pi/4] (0 best). Both (3,) vectors, normalised here."""
    z = np.asarray(palm_normal, dtype=np.float64)
    u = np.asarray(principal_axis, dtype=np.float64)
    c = float(np.dot(z, u) / (np.linalg.norm(z) * np.linalg.norm(u)))
    delta = float(np.arccos(np.clip(c, -1.0, 1.0)))
    return float(min(abs(delta - k * np.pi / 2.0) for k in range(3)))


def q_decoupled(wrench_space: np.ndarray, force_dim: int) -> tuple:
    """Q_f and Q_tau (Eqs. 26-27): the distance from the origin to the boundary of the sets of
    resultant forces and of resultant torques (0 when the origin is not strictly inside).

    wrench_space : (k, D) or (B, k, D) generators of the wrench space P (any power model); the
    force and torque sets are its projections. force_dim : 2 (planar) or 3 (spatial).
    Returns two floats or two (B,) arrays.
    """
    w, single = _batch(wrench_space)
    qf = ball_in_hull_batch(w[..., :force_dim])
    qt = ball_in_hull_batch(w[..., force_dim:])
    return (float(qf[0]), float(qt[0])) if single else (qf, qt)


def q_mnf(
    contact_wrenches: np.ndarray, normal_forces: np.ndarray, w_ext: np.ndarray
) -> float:
    """Q_MNF (Eq. 28): 1 / (the least total normal force with G f = w_ext), by linear programming.

    contact_wrenches : (n, k, D) primitive wrenches; normal_forces : (n, k) the normal force of
    each primitive (1 for the cone edges of :mod:`.contacts`); w_ext : (D,) the wrench the grasp
    must produce (e.g. minus the object's weight). Returns 0 when no contact forces produce it.
    """
    cw = np.asarray(contact_wrenches, dtype=np.float64)
    dim = cw.shape[-1]
    a_eq = cw.reshape(-1, dim).T
    cost = np.asarray(normal_forces, dtype=np.float64).reshape(-1)
    res = linprog(cost, A_eq=a_eq, b_eq=np.asarray(w_ext, dtype=np.float64),
                  bounds=[(0, None)] * a_eq.shape[1], method="highs")
    if res.status != 0 or res.fun <= 0:
        return 0.0
    return float(1.0 / res.fun)


def q_tom(wrench_space: np.ndarray, task_ellipsoid: np.ndarray) -> float:
    """Q_TOM (Eq. 31): the largest lambda with lambda * E inside P.

    wrench_space : (k, D) generators of P. task_ellipsoid : (D, D) matrix T with
    E = {T u : |u| <= 1} (columns are the scaled semi-axes), or (D,) semi-axis lengths along the
    wrench axes. For a facet a . w <= b, the support of lambda E along a is lambda |T^T a|.
    """
    w = np.asarray(wrench_space, dtype=np.float64)
    t = np.asarray(task_ellipsoid, dtype=np.float64)
    if t.ndim == 1:
        t = np.diag(t)
    hull = convex_hull(w)
    if hull is None:
        return 0.0
    a = hull.equations[:, :-1]
    b = facet_distances(hull)
    if b.min() <= FC_TOL * float(np.abs(w).max()):
        return 0.0
    reach = np.linalg.norm(a @ t, axis=1)
    return float(np.min(b / np.where(reach > 0, reach, np.inf)))


def hand_object_jacobian(g: np.ndarray, hand_jacobian: np.ndarray) -> np.ndarray:
    """H = (G^T)^+ J_h (Eq. 7). G : (D, n r), J_h : (n r, joints). Returns (D, joints)."""
    g = np.asarray(g, dtype=np.float64)
    jh = np.asarray(hand_jacobian, dtype=np.float64)
    if jh.shape[0] != g.shape[1]:
        raise ValueError(f"hand Jacobian must have {g.shape[1]} rows (n r), got {jh.shape[0]}")
    return np.linalg.pinv(g.T) @ jh


def q_dsc(h: np.ndarray) -> float:
    """Q_DSC = sigma_min(H) (Eq. 33), distance to singular hand configurations."""
    return float(q_msv(h))


def q_vme(h: np.ndarray) -> float:
    """Q_VME = sqrt(det(H H^T)) (Eq. 34), volume of the manipulability ellipsoid."""
    return float(q_vew(h))


def q_uot(h: np.ndarray) -> float:
    """Q_UOT = sigma_max(H) / sigma_min(H) (Eq. 35), uniformity of transformation (1 best);
    inf at a singular configuration."""
    sv = singular_values(h)
    smin = float(sv[-1]) if np.shape(h)[1] >= np.shape(h)[0] else 0.0
    return float(sv[0] / smin) if smin > 0 else float("inf")


def q_pfj(theta: np.ndarray, theta_mid: np.ndarray, theta_min=None, theta_max=None) -> float:
    """Q_PFJ (Eq. 36): sum of squared joint deviations from mid-range; with the joint limits,
    each normalised by its range (Q_PFJ', Eq. 37). All (joints,)."""
    dev = np.asarray(theta, dtype=np.float64) - np.asarray(theta_mid, dtype=np.float64)
    if theta_min is not None and theta_max is not None:
        rng = np.asarray(theta_max, dtype=np.float64) - np.asarray(theta_min, dtype=np.float64)
        if np.any(rng <= 0):
            raise ValueError("joint ranges must be positive (theta_max > theta_min)")
        dev = dev / rng
    return float(np.sum(dev**2))


def q_sfp(theta: np.ndarray, theta_min: np.ndarray, theta_max: np.ndarray) -> float:
    """Q_SFP (Eq. 38): similarity of finger postures. theta : (fingers, joints) joint angles with
    finger 0 the reference; limits (joints,). 0 when all fingers flex alike."""
    th = np.asarray(theta, dtype=np.float64)
    rng = np.asarray(theta_max, dtype=np.float64) - np.asarray(theta_min, dtype=np.float64)
    if np.any(rng <= 0):
        raise ValueError("joint ranges must be positive (theta_max > theta_min)")
    return float(np.sum(np.max(np.abs(th[0] - th) / rng, axis=1)))
