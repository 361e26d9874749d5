"""The MuJoCo model of a grasp trial (see :mod:`dexgen.physics.trials`): its settings
(:class:`PhysicsConfig`), the object's convex pieces (its hull, or a cached CoACD decomposition)
and the MJCF of the object, the table and the gripper."""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import trimesh

from dexgen.common.config import NON_NEGATIVE, POSITIVE, Range
from dexgen.hardware.gripper import GripperConfig, box_layout

log = logging.getLogger(__name__)

PROTOCOLS = ("default", "fast")


@dataclass(frozen=True)
class PhysicsConfig:
    """The simulated gripper, contacts and trial protocol (SI units; angles in degrees)."""

    #: "default", or "fast" (coarser step, shorter settling, closing and shake).
    protocol: str = "default"
    timestep: Annotated[float, POSITIVE] = 0.001
    density: Annotated[float, POSITIVE] = 1000.0
    grip_force: Annotated[float, POSITIVE] = 20.0
    #: Torsional friction coefficient (m); None: the labels' 2/3 mu r with r = finger_radius.
    torsion: Annotated[float | None, NON_NEGATIVE] = None
    finger_radius: Annotated[float, POSITIVE] = 0.01
    impratio: Annotated[float, POSITIVE] = 10.0
    settle_time: Annotated[float, NON_NEGATIVE] = 0.6
    unstable_deg: Annotated[float, NON_NEGATIVE] = 5.0
    approach_dist: Annotated[float, NON_NEGATIVE] = 0.1
    approach_speed: Annotated[float, POSITIVE] = 0.25
    #: At most this long at the end of the approach for the hand to settle on the grasp pose.
    reach_time: Annotated[float, NON_NEGATIVE] = 0.4
    close_time: Annotated[float, NON_NEGATIVE] = 0.3
    lift_height: Annotated[float, NON_NEGATIVE] = 0.15
    lift_speed: Annotated[float, POSITIVE] = 0.3
    shake_amplitude: Annotated[float, NON_NEGATIVE] = 0.02
    shake_frequency: Annotated[float, POSITIVE] = 2.0
    shake_cycles: Annotated[int, NON_NEGATIVE] = 1
    hold_time: Annotated[float, NON_NEGATIVE] = 0.2
    success_lift: Annotated[float, NON_NEGATIVE] = 0.1
    hand_mass: Annotated[float, POSITIVE] = 0.5
    finger_mass: Annotated[float, POSITIVE] = 0.05
    hand_stiffness: Annotated[float, POSITIVE] = 4000.0
    hand_damping: Annotated[float, POSITIVE] = 150.0
    finger_damping: Annotated[float, POSITIVE] = 40.0
    #: A mesh counts as convex when its hull's volume is within this fraction of its own.
    convex_tolerance: Annotated[float, NON_NEGATIVE] = 0.01
    coacd_threshold: Annotated[float, POSITIVE] = 0.05
    max_convex_hulls: Annotated[int, Range(ge=1, le=256)] = 16

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"physics protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        for name in ("timestep", "density", "grip_force", "approach_speed", "lift_speed",
                     "shake_frequency", "hand_mass", "finger_mass", "hand_stiffness"):
            if getattr(self, name) <= 0:
                raise ValueError(f"physics {name} must be positive, got {getattr(self, name)}")
        if self.lift_height < self.success_lift:
            raise ValueError(f"physics lift_height ({self.lift_height}) is below success_lift "
                             f"({self.success_lift}): no trial could succeed")

    def resolved(self) -> PhysicsConfig:
        """The settings the trials run with: ``fast`` doubles the step and shortens the
        settling, closing, shake and hold."""
        if self.protocol == "fast":
            return replace(self, protocol="default", timestep=2 * self.timestep,
                           settle_time=0.5 * self.settle_time, close_time=0.6 * self.close_time,
                           shake_frequency=2 * self.shake_frequency,
                           hold_time=0.5 * self.hold_time, lift_speed=1.5 * self.lift_speed,
                           approach_speed=1.5 * self.approach_speed)
        return self


def mass_properties(mesh: trimesh.Trimesh, density: float) -> tuple[float, np.ndarray]:
    """Mass (kg) and inertia (3, 3) about the centre of mass of ``mesh`` (metres) at ``density``
    (kg/m^3); a mesh without a positive-definite inertia gets its bounding box's."""
    mass = float(abs(mesh.volume)) * density
    inertia = (np.asarray(mesh.moment_inertia, dtype=np.float64) * density
               if mesh.is_volume else np.zeros((3, 3)))
    if not np.all(np.linalg.eigvalsh(inertia) > 0):  # a degenerate mesh: a solid box's
        e = np.asarray(mesh.extents, dtype=np.float64)
        inertia = np.diag(mass / 12.0 * (e[[1, 0, 0]] ** 2 + e[[2, 2, 1]] ** 2))
    return mass, inertia


def is_convex(mesh: trimesh.Trimesh, tolerance: float) -> bool:
    """Whether a closed mesh fills its convex hull to within ``tolerance`` of the volume."""
    vol = float(abs(mesh.volume))
    return vol > 0 and float(mesh.convex_hull.volume) <= (1.0 + tolerance) * vol


def convex_parts(mesh: trimesh.Trimesh, cfg: PhysicsConfig,
                 cache_dir: str | Path | None = None, key: str | None = None
                 ) -> list[np.ndarray]:
    """Vertices (V_i, 3) of the convex pieces of ``mesh`` (object frame): its hull when convex,
    else CoACD's decomposition, read from / written to ``cache_dir/<key>-<settings>.npz`` when
    both are given (``key`` the mesh's sha256)."""
    if is_convex(mesh, cfg.convex_tolerance):
        return [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)]
    settings = hashlib.sha256(json.dumps(
        [cfg.coacd_threshold, cfg.max_convex_hulls], sort_keys=True).encode()).hexdigest()[:12]
    path = Path(cache_dir) / f"{key}-{settings}.npz" if cache_dir and key else None
    if path is not None and path.exists():
        try:
            with np.load(path) as z:
                return [z[f"part{i}"] for i in range(int(z["count"]))]
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache file is redone
    parts = None
    for seed in COACD_SEEDS:
        parts = _coacd_isolated(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                                cfg.coacd_threshold, cfg.max_convex_hulls, seed)
        if parts is not None:
            break
    if parts is None:  # CoACD aborted on every seed: the hull, said once per mesh
        log.warning("CoACD failed on the mesh %s (seeds %s); its convex hull stands in",
                    key or "(unnamed)", list(COACD_SEEDS))
        parts = [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)]
    if path is not None:
        from dexgen.common.files import atomic_path

        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, ".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, count=len(parts), **{f"part{i}": p for i, p in enumerate(parts)})
    return parts


#: The CoACD seeds tried in turn when one aborts.
COACD_SEEDS = (0, 1, 2)


def _run_coacd(conn, vertices, faces, threshold, max_hulls, seed) -> None:
    import coacd

    coacd.set_log_level("error")
    pieces = coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=threshold,
                             max_convex_hull=max_hulls, seed=seed)
    conn.send([np.asarray(v, dtype=np.float64) for v, _ in pieces if len(v) >= 4])
    conn.close()


def _coacd_isolated(vertices: np.ndarray, faces: np.ndarray, threshold: float, max_hulls: int,
                    seed: int) -> list[np.ndarray] | None:
    """CoACD's convex pieces (V_i, 3) of a mesh, run in a forked child process: None when it
    dies (CoACD aborts the process on some degenerate triangles instead of raising)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_run_coacd, args=(send, vertices, faces, threshold, max_hulls,
                                                 seed))
    child.start()
    send.close()
    try:
        parts = recv.recv()
    except EOFError:
        parts = None
    child.join()
    return parts if child.exitcode == 0 else None


def _floats(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(values))


def hand_xml(gripper: GripperConfig, cfg: PhysicsConfig) -> tuple[str, str]:
    """The MJCF of the gripper at full opening: (its ``hand`` body for the worldbody, its
    equality and actuator blocks)."""
    w = gripper.max_width
    jaw_l, jaw_r, palm = box_layout(gripper)
    kp, kv = cfg.hand_stiffness, cfg.hand_damping
    hand_joints = "\n".join(
        f'<joint name="hand_{a}" type="slide" axis="{ax}" damping="{kv}" range="-5 5"/>'
        for a, ax in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
    hand_act = "\n".join(f'<position name="act_{a}" joint="hand_{a}" kp="{kp}"/>' for a in "xyz")
    finger_kp = 4.0 * cfg.grip_force / w  # >= 2 grip_force short of the target w: saturated
    force = f"{-cfg.grip_force:.9g} {cfg.grip_force:.9g}"
    fingers = "\n".join(
        f'''  <body name="finger_{side}" pos="{_floats(jaw.centre)}" gravcomp="1">
    <joint name="finger_{side}" type="slide" axis="{axis} 0 0" range="0 {w / 2}"
           damping="{cfg.finger_damping}"/>
    <inertial pos="0 0 0" mass="{cfg.finger_mass}" diaginertia="1e-5 1e-5 1e-5"/>
    <geom name="pad_{side}" type="box" size="{_floats(jaw.extents / 2)}" class="contact" mass="0"/>
  </body>''' for side, jaw, axis in (("l", jaw_l, 1), ("r", jaw_r, -1)))
    body = f"""<body name="hand" pos="0 0 0" gravcomp="1">
{hand_joints}
<body name="palm" gravcomp="1">
  <inertial pos="0 0 0" mass="{cfg.hand_mass}" diaginertia="1e-3 1e-3 1e-3"/>
  <geom name="palm" type="box" size="{_floats(palm.extents / 2)}" pos="{_floats(palm.centre)}"
        class="contact" mass="0"/>
{fingers}
</body>
</body>"""
    equality = '<joint joint1="finger_l" joint2="finger_r" polycoef="0 1 0 0 0"/>'
    control = f"""<equality>{equality}</equality>
<actuator>
{hand_act}
<position name="close_l" joint="finger_l" kp="{finger_kp:.9g}" forcerange="{force}"/>
<position name="close_r" joint="finger_r" kp="{finger_kp:.9g}" forcerange="{force}"/>
</actuator>"""
    return body, control


def model_header(name: str, cfg: PhysicsConfig) -> str:
    """The compiler, option and default blocks of the trials' MJCF models."""
    return f"""<mujoco model="{name}">
<compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
<option timestep="{cfg.timestep}" cone="elliptic" impratio="{cfg.impratio}" gravity="0 0 -9.81"/>
<default>
  <default class="contact"><geom condim="4" friction="0.5 0.003 0" solref="0.005 1"/></default>
</default>"""


def scene_xml(parts: list[np.ndarray], mass: float, inertia: np.ndarray,
              gripper: GripperConfig, cfg: PhysicsConfig) -> str:
    """The MJCF of one object (convex pieces (V_i, 3), mass kg, inertia (3, 3) about its centre
    of mass at the object frame's origin), the table and the gripper at full opening."""
    meshes = "\n".join(f'<mesh name="part{i}" vertex="{_floats(p)}"/>' for i, p in enumerate(parts))
    geoms = "\n".join(f'<geom name="obj{i}" type="mesh" mesh="part{i}" class="contact"/>'
                      for i in range(len(parts)))
    full = _floats([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                    inertia[1, 2]])
    hand, control = hand_xml(gripper, cfg)
    return f"""{model_header("grasp_trial", cfg)}
<asset>
{meshes}
</asset>
<worldbody>
<geom name="table" type="plane" size="2 2 0.1" class="contact"/>
<body name="object" pos="0 0 0.2">
  <freejoint name="object"/>
  <inertial pos="0 0 0" mass="{mass:.9g}" fullinertia="{full}"/>
{geoms}
</body>
{hand}
</worldbody>
{control}
</mujoco>"""


def matrix_wxyz(q: np.ndarray) -> np.ndarray:
    """The rotation matrix (3, 3) of a quaternion (w, x, y, z), as MuJoCo stores them."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()
