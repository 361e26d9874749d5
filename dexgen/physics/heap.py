"""Several objects settling together on the table in MuJoCo (a heap), optionally inside walls.

The objects are free bodies made of their convex pieces (:func:`dexgen.physics.model.convex_parts`),
the table is the plane z = 0, and the walls, when there are any, are four boxes around the origin
whose collisions can be switched off (a drop box lifted away) between two settles. The sampler
that chooses which objects and where they start is :mod:`dexgen.scene.heap`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from dexgen.common.transforms import pose_to_quaternion
from dexgen.hardware.gripper import GripperConfig
from dexgen.physics.model import (
    PhysicsConfig,
    _floats,
    convex_parts,
    hand_xml,
    mass_properties,
    matrix_wxyz,
    model_header,
)
from dexgen.physics.trials import PhysicsScene

#: Wall thickness (m): thick enough that a falling object cannot pass through in one step.
WALL = 0.05
#: Where objects wait for their turn in a drop (m along x, apart by PARK_GAP): far from the
#: heap, resting on the table.
PARK, PARK_GAP = 10.0, 1.0


@dataclass(frozen=True)
class HeapBody:
    """One object of a heap: its convex pieces (V_i, 3) in its frame O, mass (kg) and inertia
    (3, 3) about its centre of mass at O's origin."""

    parts: tuple[np.ndarray, ...]
    mass: float
    inertia: np.ndarray


def heap_body(mesh: trimesh.Trimesh, cfg: PhysicsConfig, cache_dir=None,
              key: str | None = None) -> HeapBody:
    """The body of ``mesh`` (object frame, centre of mass at the origin) at ``cfg.density``."""
    mass, inertia = mass_properties(mesh, cfg.density)
    return HeapBody(tuple(convex_parts(mesh, cfg, cache_dir, key)), mass, inertia)


def heap_xml(bodies: list[HeapBody], cfg: PhysicsConfig,
             walls: tuple[float, float] | None = None) -> str:
    """The MJCF of ``bodies`` as free bodies ``obj{k}``, the table, and, with ``walls`` =
    (inner half-width, height) in metres, four walls around the origin (geoms ``wall0..3``)."""
    assets, bodies_xml = [], []
    for k, b in enumerate(bodies):
        assets += [f'<mesh name="o{k}p{i}" vertex="{_floats(p)}"/>' for i, p in enumerate(b.parts)]
        geoms = "\n".join(f'  <geom name="o{k}p{i}" type="mesh" mesh="o{k}p{i}" class="contact"/>'
                          for i in range(len(b.parts)))
        J = b.inertia
        full = _floats([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])
        bodies_xml.append(f"""<body name="obj{k}" pos="0 0 {1.0 + k}">
  <freejoint name="obj{k}"/>
  <inertial pos="0 0 0" mass="{b.mass:.9g}" fullinertia="{full}"/>
{geoms}
</body>""")
    wall_xml = ""
    if walls is not None:
        half, height = walls
        t = WALL / 2
        boxes = [((half + t, 0), (t, half + WALL, height / 2)),
                 ((-half - t, 0), (t, half + WALL, height / 2)),
                 ((0, half + t), (half + WALL, t, height / 2)),
                 ((0, -half - t), (half + WALL, t, height / 2))]
        wall_xml = "\n".join(
            f'<geom name="wall{i}" type="box" pos="{x:.9g} {y:.9g} {height / 2:.9g}" '
            f'size="{_floats(size)}" class="contact"/>' for i, ((x, y), size) in enumerate(boxes))
    return f"""{model_header("heap", cfg)}
<asset>
{chr(10).join(assets)}
</asset>
<worldbody>
<geom name="table" type="plane" size="2 2 0.1" class="contact"/>
{wall_xml}
{chr(10).join(bodies_xml)}
</worldbody>
</mujoco>"""


def free_poses(data, qpos_addresses: np.ndarray) -> np.ndarray:
    """The poses X_WO (N, 4, 4) of the free bodies whose joints start at ``qpos_addresses``
    (N,) in MuJoCo's ``data.qpos``."""
    out = np.tile(np.eye(4), (len(qpos_addresses), 1, 1))
    for k, a in enumerate(qpos_addresses):
        q = data.qpos[a:a + 7]
        out[k, :3, :3] = matrix_wxyz(q[3:])
        out[k, :3, 3] = q[:3]
    return out


class HeapSimulation:
    """MuJoCo with ``bodies`` on the table, and ``walls`` (inner half-width, height) or none."""

    def __init__(self, bodies: list[HeapBody], cfg: PhysicsConfig | None = None,
                 walls: tuple[float, float] | None = None) -> None:
        from dexgen.physics.trials import require_physics

        self.mj = require_physics()
        self.cfg = (cfg or PhysicsConfig()).resolved()
        self.model = self.mj.MjModel.from_xml_string(heap_xml(bodies, self.cfg, walls))
        self.data = self.mj.MjData(self.model)
        m = self.model
        self._qpos = np.array([m.jnt_qposadr[m.joint(f"obj{k}").id] for k in range(len(bodies))])
        self._dof = np.array([m.jnt_dofadr[m.joint(f"obj{k}").id] for k in range(len(bodies))])
        self._walls = np.array([m.geom(f"wall{i}").id for i in range(4)]) if walls else None

    def walls(self, on: bool) -> None:
        """Switch the walls' collisions on or off (no-op without walls)."""
        if self._walls is not None:
            self.model.geom_contype[self._walls] = int(on)
            self.model.geom_conaffinity[self._walls] = int(on)

    def poses(self) -> np.ndarray:
        """The objects' poses X_WO (N, 4, 4) now."""
        return free_poses(self.data, self._qpos)

    def settle(self, X_WO: np.ndarray, seconds: float, friction: float = 0.5) -> np.ndarray:
        """Release the objects at X_WO (N, 4, 4) at rest and simulate ``seconds``; their poses
        (N, 4, 4) at the end."""
        self.mj.mj_resetData(self.model, self.data)
        self.model.geom_friction[:, 0] = friction
        for k, a in enumerate(self._qpos):
            self.data.qpos[a:a + 7] = pose_to_quaternion(X_WO[k])
        self.mj.mj_forward(self.model, self.data)
        return self.run(seconds)

    def drop(self, X_WO: np.ndarray, seconds_each: float, friction: float = 0.5) -> np.ndarray:
        """Drop the objects one after the other: object k released at rest at X_WO[k] (N, 4,
        4) once the ones before it have had ``seconds_each`` (the objects still waiting rest
        far away); their poses (N, 4, 4) when the last has had its time."""
        mj, m, d = self.mj, self.model, self.data
        mj.mj_resetData(m, d)
        m.geom_friction[:, 0] = friction
        for k, a in enumerate(self._qpos):
            d.qpos[a:a + 7] = [PARK + PARK_GAP * k, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]
        for k, a in enumerate(self._qpos):
            d.qpos[a:a + 7] = pose_to_quaternion(X_WO[k])
            d.qvel[self._dof[k]:self._dof[k] + 6] = 0.0
            mj.mj_forward(m, d)
            self.run(seconds_each)
        return self.poses()

    def run(self, seconds: float) -> np.ndarray:
        """Simulate ``seconds`` more from the current state; the poses (N, 4, 4) at the end."""
        steps = int(round(seconds / self.model.opt.timestep))
        if steps > 0:
            self.mj.mj_step(self.model, self.data, nstep=steps)
        return self.poses()


def heap_trial_xml(bodies: list[HeapBody], gripper: GripperConfig, cfg: PhysicsConfig,
                   walls: tuple[float, float] | None = None) -> str:
    """The MJCF of a heap (as :func:`heap_xml`) with the gripper of the grasp trials."""
    scene = heap_xml(bodies, cfg, walls)
    hand, control = hand_xml(gripper, cfg)
    return scene.replace("</worldbody>\n</mujoco>", f"{hand}\n</worldbody>\n{control}\n</mujoco>")


class HeapTrialScene(PhysicsScene):
    """Grasp trials on one object of a settled heap (the others, the table and any walls around
    it), with the protocol of :class:`dexgen.physics.trials.PhysicsScene`: approach, close,
    lift, shake. Every trial starts from the heap's settled poses ``X_WO`` (N, 4, 4); a touch of
    any object on the way in counts as an approach contact, a touch of a wall as the table's.
    """

    def __init__(self, bodies: list[HeapBody], X_WO: np.ndarray,
                 gripper: GripperConfig | None = None, cfg: PhysicsConfig | None = None,
                 walls: tuple[float, float] | None = None) -> None:
        from dexgen.physics.trials import HAND, OBJECT, TABLE, require_physics

        self.mj = require_physics()
        self.cfg = (cfg or PhysicsConfig()).resolved()
        self.gripper = gripper or GripperConfig()
        self.X_WO = np.asarray(X_WO, dtype=np.float64).reshape(-1, 4, 4)
        if len(self.X_WO) != len(bodies):
            raise ValueError(f"a heap trial needs one pose per object, got {len(bodies)} "
                             f"objects and {len(self.X_WO)} poses")
        self.model = self.mj.MjModel.from_xml_string(
            heap_trial_xml(bodies, self.gripper, self.cfg, walls))
        self.data = self.mj.MjData(self.model)
        m = self.model
        self._palm_body = m.body("palm").id
        self._geoms_of = [np.array([m.geom(f"o{k}p{i}").id for i in range(len(b.parts))])
                          for k, b in enumerate(bodies)]
        self._qpos_of = np.array([m.jnt_qposadr[m.joint(f"obj{k}").id]
                                  for k in range(len(bodies))])
        walls_ids = [m.geom(f"wall{i}").id for i in range(4)] if walls else []
        self._table = m.geom("table").id
        self._pads = (m.geom("pad_l").id, m.geom("pad_r").id)
        self._hand_geoms = np.array([m.geom(n).id for n in ("palm", "pad_l", "pad_r")])
        objects = np.concatenate(self._geoms_of)
        self._contact_geoms = np.concatenate([objects, [self._table], walls_ids,
                                              self._hand_geoms]).astype(np.int64)
        self._group = np.zeros(m.ngeom, dtype=np.int64)
        self._group[objects] = OBJECT
        self._group[[self._table, *walls_ids]] = TABLE
        self._group[self._hand_geoms] = HAND
        self._hand_qpos = np.array([m.jnt_qposadr[m.joint(f"hand_{a}").id] for a in "xyz"])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(n).id]
                                      for n in ("finger_l", "finger_r")])
        self._settled = {}
        self.target(0)

    def target(self, k: int) -> None:
        """Make object ``k`` the one the next trials grasp and judge."""
        self._obj_geoms = self._geoms_of[k]
        self._obj_qpos = int(self._qpos_of[k])
        self._target = k

    def settle(self, X_WO: np.ndarray, mu: float) -> tuple[np.ndarray, float]:
        """The heap is settled already: the target's pose as given, no rotation."""
        return np.asarray(X_WO, dtype=np.float64), 0.0

    def _reset(self, mu: float, X_WO: np.ndarray) -> None:
        """A fresh simulation with friction ``mu``, every object at its heap pose (the target
        at X_WO)."""
        self.mj.mj_resetData(self.model, self.data)
        self._set_friction(mu)
        for k, a in enumerate(self._qpos_of):
            X = X_WO if k == self._target else self.X_WO[k]
            self.data.qpos[a:a + 7] = pose_to_quaternion(X)

    def poses(self) -> np.ndarray:
        """Every object's pose X_WO (N, 4, 4) at this moment of the simulation (after a trial:
        where the trial left them)."""
        return free_poses(self.data, self._qpos_of)

    def trial_on(self, k: int, X_WG: np.ndarray, mu: float, frames: list | None = None):
        """Execute the grasp X_WG (4, 4; world frame) on object ``k`` of the heap; a
        :class:`dexgen.physics.trials.TrialResult` judged on that object."""
        self.target(k)
        X_OG = np.linalg.inv(self.X_WO[k]) @ np.asarray(X_WG, dtype=np.float64)
        return self.trial(self.X_WO[k], X_OG, mu, frames)
