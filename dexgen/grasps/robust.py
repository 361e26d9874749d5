"""Robust epsilon: the Monte Carlo mean of the Ferrari-Canny epsilon under pose and friction noise.

For every grasp (object frame ``O``) and state friction ``mu``, ``num_samples`` perturbations are
drawn (defaults as Dex-Net 2.0's configuration):

* the object pose ``dX_obj``: translation N(0, 0.01^2) m and rotation vector N(0, 0.01^2) rad per
  axis (about the centre of mass);
* the gripper pose ``dX_grip`` in the grasp frame: translation N(0, 0.005^2) m and rotation
  N(0, 0.001^2) rad per axis;
* the friction ``mu' ~ N(mu, 0.1^2)``, clipped at 0.

The perturbed grasp seen from the perturbed object is ``X_O'G' = dX_obj^-1 X_OG dX_grip``; its jaws
close on the mesh (:func:`dexgen.grasps.antipodal.close_jaws`) and the two contacts are soft fingers
with 8 cone faces, torsion ``gamma = 2/3 mu' r`` (a uniformly pressed disc of the finger radius
r = 0.01 m), torques about the centre of mass, and a common power source. A sample whose jaws
miss the object scores 0.

Torque scaling: ``s = 1 / rho`` with ``rho = 0.1 m`` by default (torques in units of 0.1 N m per
unit total normal force; the object sizes are 0.04 to 0.2 m). The torque scaling sets the scale of
epsilon: a good grasp is limited by the torsion its pads resist, about ``s gamma`` (0.033 here), so
with Dex-Net's threshold delta = 0.002 a grasp is positive when its closure survives a fair share
of the perturbations. Measured on 12 procedural objects (1,045 table-parallel datapoints):
``rho = 1 m`` gives 2.3 % positives (epsilon is capped near 0.0033), ``rho = 0.1 m`` 18.7 %
(``dexgen label-stats`` on 40 objects of seed 0: 32.3 %); Dex-Net 2.0's data had 21.2 %.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from dexgen.common.config import NON_NEGATIVE, POSITIVE, Range
from dexgen.grasps.antipodal import close_jaws
from dexgen.mechanics.contacts import ContactModel, primitive_wrenches, tangent_basis
from dexgen.mechanics.soft_pair import epsilon_soft_pair
from dexgen.scene.raycast import MeshRayCaster


@dataclass(frozen=True)
class RobustConfig:
    """Robust epsilon parameters (defaults as Dex-Net 2.0)."""

    num_samples: Annotated[int, Range(ge=1, le=10_000)] = 25
    friction_sigma: Annotated[float, NON_NEGATIVE] = 0.1
    grasp_trans_sigma: Annotated[float, NON_NEGATIVE] = 0.005
    grasp_rot_sigma: Annotated[float, NON_NEGATIVE] = 0.001
    obj_trans_sigma: Annotated[float, NON_NEGATIVE] = 0.01
    obj_rot_sigma: Annotated[float, NON_NEGATIVE] = 0.01
    num_cone_faces: Annotated[int, Range(ge=3, le=64)] = 8
    finger_radius: Annotated[float, NON_NEGATIVE] = 0.01
    torque_scaling: Annotated[float, POSITIVE] = 10.0

    #: Removed options, at the value at which they did nothing (:mod:`dexgen.common.config`).
    RETIRED: ClassVar[dict[str, object]] = {"jaw_landing": False}


@dataclass(frozen=True)
class RobustLabels:
    """Per grasp (G,): robust epsilon mean and std, unperturbed epsilon and force closure."""

    robust_epsilon: np.ndarray
    robust_epsilon_std: np.ndarray
    epsilon: np.ndarray
    force_closure: np.ndarray


def grasp_rotations(axes: np.ndarray) -> np.ndarray:
    """R_OG (G, 3, 3) with the closing axis as x_G (the other axes fixed deterministically)."""
    a = np.asarray(axes, dtype=np.float64)
    t1, _ = tangent_basis(a)
    return np.stack([a, t1, np.cross(a, t1)], axis=-1)


def contact_wrenches(caster: MeshRayCaster, centers: np.ndarray, axes: np.ndarray,
                     mu: np.ndarray, opening: float, cfg: RobustConfig
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Soft-finger primitive wrenches of grasps closing on the mesh.

    centers, axes : (n, 3) object frame; mu : (n,). Returns wrenches (k, 2, 2m, 6) of the k valid
    grasps and their indices (k,) (grasps whose jaws miss the object are left out).
    """
    points, normals, valid = close_jaws(caster, centers, axes, opening)
    idx = np.flatnonzero(valid)
    mu_v = np.clip(np.asarray(mu, dtype=np.float64)[idx], 0.0, None)
    model = ContactModel("soft", cfg.num_cone_faces, finger_radius=cfg.finger_radius)
    w = primitive_wrenches(points[idx].reshape(-1, 2, 3), normals[idx].reshape(-1, 2, 3), mu_v,
                           model, np.zeros(3), cfg.torque_scaling,
                           torsion=2.0 / 3.0 * mu_v * cfg.finger_radius)
    return w, idx


def contact_epsilon(caster: MeshRayCaster, centers: np.ndarray, axes: np.ndarray,
                    mu: np.ndarray, opening: float, cfg: RobustConfig
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Epsilon and force closure (n,) of grasps (n, 3) closing on the mesh, friction (n,)."""
    eps = np.zeros(len(centers))
    fc = np.zeros(len(centers), dtype=bool)
    w, idx = contact_wrenches(caster, centers, axes, mu, opening, cfg)
    if len(idx):
        eps[idx], fc[idx], _ = epsilon_soft_pair(w)
    return eps, fc


def perturb_grasps(centers: np.ndarray, axes: np.ndarray, mu: float, rng: np.random.Generator,
                   cfg: RobustConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``num_samples`` perturbed copies of each grasp, seen from the perturbed object.

    Returns centres (G S, 3), axes (G S, 3) and frictions (G S,), grasp-major.
    """
    g, s = len(centers), cfg.num_samples
    X_OG = np.tile(np.eye(4), (g, 1, 1))
    X_OG[:, :3, :3] = grasp_rotations(axes)
    X_OG[:, :3, 3] = centers
    X_new, mu_s = perturb_poses(X_OG, mu, s, rng, cfg)
    return X_new[:, :3, 3], X_new[:, :3, 0], mu_s


def perturb_poses(X_OG: np.ndarray, mu: float, count: int, rng: np.random.Generator,
                  cfg: RobustConfig) -> tuple[np.ndarray, np.ndarray]:
    """``count`` perturbed copies of each grasp pose X_OG (G, 4, 4), seen from the perturbed
    object, and their frictions: X_O'G' (G count, 4, 4) and mu' (G count,), grasp-major.

    X_O'G' = dX_obj^-1 X_OG dX_grip: R' = dR_o^T R dR_g, t' = dR_o^T (R dt_g + t - dt_o).
    """
    X_OG = np.asarray(X_OG, dtype=np.float64).reshape(-1, 4, 4)
    n = len(X_OG) * count
    dR_o = Rotation.from_rotvec(rng.normal(0, cfg.obj_rot_sigma, (n, 3))).as_matrix()
    dt_o = rng.normal(0, cfg.obj_trans_sigma, (n, 3))
    dR_g = Rotation.from_rotvec(rng.normal(0, cfg.grasp_rot_sigma, (n, 3))).as_matrix()
    dt_g = rng.normal(0, cfg.grasp_trans_sigma, (n, 3))
    mu_s = np.clip(rng.normal(mu, cfg.friction_sigma, n), 0.0, None)
    R = np.repeat(X_OG[:, :3, :3], count, axis=0)
    t = np.repeat(X_OG[:, :3, 3], count, axis=0)
    dR_oT = np.swapaxes(dR_o, -1, -2)
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = dR_oT @ R @ dR_g
    out[:, :3, 3] = np.einsum("nij,nj->ni", dR_oT, np.einsum("nij,nj->ni", R, dt_g) + t - dt_o)
    return out, mu_s


def robust_epsilon(caster: MeshRayCaster, centers: np.ndarray, axes: np.ndarray, mu: float,
                   opening: float, rng: np.random.Generator,
                   cfg: RobustConfig | None = None) -> RobustLabels:
    """Robust labels of grasps (centres (G, 3), axes (G, 3), object frame) at friction ``mu``."""
    cfg = cfg or RobustConfig()
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    g, s = len(c), cfg.num_samples
    eps0, fc0 = contact_epsilon(caster, c, a, np.full(g, mu), opening, cfg)
    if g == 0:
        return RobustLabels(np.zeros(0), np.zeros(0), eps0, fc0)
    c_s, a_s, mu_s = perturb_grasps(c, a, mu, rng, cfg)
    eps, _ = contact_epsilon(caster, c_s, a_s, mu_s, opening, cfg)
    eps = eps.reshape(g, s)
    return RobustLabels(eps.mean(axis=1), eps.std(axis=1), eps0, fc0)
