"""Contact models, linearised friction cones, primitive wrenches and the grasp matrix.

Conventions (shared by every function of :mod:`dexgen.mechanics`):

* A grasp has ``n`` contacts with points ``p`` and *inward* unit normals ``n`` (pointing into the
  object), in a space of dimension ``d`` = 2 (planar) or 3 (spatial).
* A wrench is ``w = (f, s * tau)`` with ``tau = (p - o) x f`` about the torque origin ``o`` and the
  torque scaling ``s = 1 / rho``. Planar wrenches are ``(f_x, f_y, s * tau_z)`` (dimension D = 3),
  spatial ones ``(f, s * tau)`` (D = 6).
* The friction cone is linearised with ``m`` edges ``n + mu * t_j`` (not normalised, so every
  primitive force has a unit normal component). Planar cones always have the two edges
  ``n +/- mu * t``.
* Contact models:

  - ``"frictionless"``: one primitive wrench per contact, the normal ``n``.
  - ``"hard"`` (hard finger, Coulomb cone): the ``m`` cone edges.
  - ``"soft"`` (soft finger): the force cone times a torsion ``|tau_n| <= gamma * f_n`` about the
    normal. Its exact linearisation is the prism of the ``2 m`` wrenches
    ``(n + mu t_j, s ((p - o) x (n + mu t_j) +/- gamma n))``: each primitive has unit normal force.
  - ``"soft"`` with ``dexnet=True``: Dex-Net's ``ferrari_canny_L1`` wrench set, the ``m`` hard
    edges plus two pure-torsion columns ``(0, +/- pi r^2 mu s n)`` for the finger radius ``r``.

Arrays are batch-first: ``points : (B, n, d)``; a single grasp ``(n, d)`` is accepted and the batch
axis is dropped again on output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CONTACT_MODELS = ("frictionless", "hard", "soft")


@dataclass(frozen=True)
class ContactModel:
    """How contacts turn into primitive wrenches.

    Attributes
    ----------
    kind : "frictionless", "hard" or "soft".
    num_cone_faces : edges of the linearised friction cone (spatial; planar cones have 2).
    torsion : soft fingers only, the torsional coefficient gamma (m): ``|tau_n| <= gamma f_n``.
    dexnet : soft fingers only, build the wrench set as Dex-Net's ``ferrari_canny_L1``.
    finger_radius : the finger radius r (m) of the Dex-Net torsion columns.
    """

    kind: str = "hard"
    num_cone_faces: int = 8
    torsion: float = 0.0
    dexnet: bool = False
    finger_radius: float = 0.01

    def __post_init__(self) -> None:
        if self.kind not in CONTACT_MODELS:
            raise ValueError(f"contact model must be one of {CONTACT_MODELS}, got {self.kind!r}")
        if self.num_cone_faces < 2:
            raise ValueError(f"num_cone_faces must be >= 2, got {self.num_cone_faces}")
        if self.torsion < 0 or self.finger_radius < 0:
            raise ValueError("torsion and finger_radius must be >= 0")

    def primitives_per_contact(self, dim: int) -> int:
        """Number of primitive wrenches a contact contributes in a ``dim``-D space."""
        if self.kind == "frictionless":
            return 1
        m = 2 if dim == 2 else self.num_cone_faces
        if self.kind == "hard":
            return m
        if dim == 2:
            raise ValueError("soft-finger contacts exist only for spatial (3-D) grasps")
        return m + 2 if self.dexnet else 2 * m

    def components_per_contact(self, dim: int) -> int:
        """The number r of independent force components of a contact (Roa & Suarez, Sect. 2.1)."""
        if self.kind == "frictionless":
            return 1
        if self.kind == "hard":
            return dim
        return 4


def as_batch(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Validate contact arrays and give them a batch axis.

    Returns ``points, normals`` as ``(B, n, d)`` float64 and whether a batch axis was added.
    """
    p = np.asarray(points, dtype=np.float64)
    nr = np.asarray(normals, dtype=np.float64)
    single = p.ndim == 2
    if single:
        p, nr = p[None], nr[None]
    if p.ndim != 3 or p.shape[-1] not in (2, 3):
        raise ValueError(f"points must be (n, d) or (B, n, d) with d in (2, 3), got {p.shape}")
    if nr.shape != p.shape:
        raise ValueError(f"normals must have the shape of points {p.shape}, got {nr.shape}")
    return p, nr, single


def tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents ``t1, t2`` with ``(t1, t2, n)`` right-handed and orthonormal.

    normals : (..., 3) unit vectors. Returns two (..., 3) arrays. The construction is deterministic
    (t1 is perpendicular to the world axis least aligned with ``n``) so that results repeat.
    """
    n = np.asarray(normals, dtype=np.float64)
    axis = np.zeros_like(n)
    idx = np.argmin(np.abs(n), axis=-1)
    np.put_along_axis(axis, idx[..., None], 1.0, axis=-1)
    t1 = np.cross(n, axis)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def friction_cone_edges(
    normals: np.ndarray, mu: np.ndarray | float, num_faces: int = 8
) -> np.ndarray:
    """Edges of the linearised friction cone, ``n + mu * t_j``.

    normals : (..., d) inward unit normals, d in (2, 3).
    mu : friction coefficient, scalar or broadcastable to ``normals.shape[:-1]``.
    Returns (..., m, d) with m = 2 for d = 2 and m = ``num_faces`` for d = 3.
    """
    n = np.asarray(normals, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)[..., None, None]
    if n.shape[-1] == 2:
        t = np.stack([-n[..., 1], n[..., 0]], axis=-1)
        signs = np.array([1.0, -1.0])[:, None]
        return n[..., None, :] + mu * signs * t[..., None, :]
    t1, t2 = tangent_basis(n)
    theta = 2.0 * np.pi * np.arange(num_faces) / num_faces
    tang = np.cos(theta)[:, None] * t1[..., None, :] + np.sin(theta)[:, None] * t2[..., None, :]
    return n[..., None, :] + mu * tang


def _torques(arms: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Torque of ``forces`` (..., d) at lever arms (..., d): (...,) for d = 2, else (..., 3)."""
    if arms.shape[-1] == 2:
        return arms[..., 0] * forces[..., 1] - arms[..., 1] * forces[..., 0]
    return np.cross(arms, forces)


def primitive_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray | float,
    model: ContactModel,
    torque_origin: np.ndarray | None = None,
    torque_scaling: float = 1.0,
    torsion: np.ndarray | None = None,
) -> np.ndarray:
    """Primitive wrenches of every contact.

    points, normals : (B, n, d) or (n, d); normals inward and unit.
    mu : scalar or (B,) friction coefficients (ignored for frictionless contacts).
    torque_origin : (d,) or (B, d) torque reference point, default the origin.
    torque_scaling : the factor s = 1 / rho applied to torques.
    torsion : soft fingers only, (B,) torsional coefficients overriding ``model.torsion``.
    Returns (B, n, k, D) (or (n, k, D) for one grasp) with k = ``model.primitives_per_contact(d)``
    and D = 3 (planar) or 6 (spatial).
    """
    p, nr, single = as_batch(points, normals)
    bsz, ncon, dim = p.shape
    origin = np.zeros(dim) if torque_origin is None else np.asarray(torque_origin, dtype=np.float64)
    arms = p - origin.reshape(-1, 1, dim) if origin.ndim == 2 else p - origin
    mu_b = np.broadcast_to(np.asarray(mu, dtype=np.float64), (bsz,))[:, None]
    if model.kind == "frictionless":
        forces = nr[:, :, None, :]
    else:
        forces = friction_cone_edges(nr, np.broadcast_to(mu_b, (bsz, ncon)), model.num_cone_faces)
    tau = _torques(arms[:, :, None, :], forces) * torque_scaling
    if dim == 2:
        w = np.concatenate([forces, tau[..., None]], axis=-1)
    elif model.kind != "soft":
        w = np.concatenate([forces, tau], axis=-1)
    elif model.dexnet:
        w_edges = np.concatenate([forces, tau], axis=-1)
        mag = np.pi * model.finger_radius**2 * mu_b[..., None] * torque_scaling
        twist = mag * nr  # (B, n, 3)
        zeros = np.zeros_like(twist)
        w_tors = np.stack(
            [np.concatenate([zeros, twist], -1), np.concatenate([zeros, -twist], -1)], axis=2
        )
        w = np.concatenate([w_edges, w_tors], axis=2)
    else:
        gamma = model.torsion if torsion is None else np.asarray(torsion, dtype=np.float64)
        gamma = np.broadcast_to(gamma, (bsz,))[:, None, None, None]
        tors = (gamma * torque_scaling) * nr[:, :, None, :]
        w = np.concatenate(
            [np.concatenate([forces, tau + tors], -1), np.concatenate([forces, tau - tors], -1)],
            axis=2,
        )
    return w[0] if single else w


def grasp_matrix(
    points: np.ndarray,
    normals: np.ndarray,
    model: ContactModel,
    torque_origin: np.ndarray | None = None,
    torque_scaling: float = 1.0,
) -> np.ndarray:
    """The grasp matrix G mapping contact-frame force components to the object wrench.

    The columns of contact i are the wrenches of a unit force along ``n_i`` (all models), along the
    tangents (hard and soft fingers), and of a unit torsion about ``n_i`` (soft fingers).
    points, normals : (B, n, d) or (n, d). Returns (B, D, n * r) (or (D, n * r)).
    """
    p, nr, single = as_batch(points, normals)
    bsz, ncon, dim = p.shape
    origin = np.zeros(dim) if torque_origin is None else np.asarray(torque_origin, dtype=np.float64)
    arms = p - origin.reshape(-1, 1, dim) if origin.ndim == 2 else p - origin
    if dim == 2:
        tangent = np.stack([-nr[..., 1], nr[..., 0]], -1)
        dirs = [nr] if model.kind == "frictionless" else [nr, tangent]
    else:
        t1, t2 = tangent_basis(nr)
        dirs = [nr] if model.kind == "frictionless" else [nr, t1, t2]
    f = np.stack(dirs, axis=2)  # (B, n, r_f, d)
    tau = _torques(arms[:, :, None, :], f) * torque_scaling
    cols = np.concatenate([f, tau[..., None] if dim == 2 else tau], axis=-1)
    if dim == 3 and model.kind == "soft":
        tors = np.concatenate([np.zeros_like(nr), nr * torque_scaling], axis=-1)[:, :, None, :]
        cols = np.concatenate([cols, tors], axis=2)
    g = cols.reshape(bsz, -1, cols.shape[-1]).transpose(0, 2, 1)
    return g[0] if single else g
