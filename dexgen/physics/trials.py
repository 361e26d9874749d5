"""Physical grasp trials in MuJoCo: does a grasp the analytic label calls good actually hold?

The optional extra ``physics`` (``pip install -e '.[physics]'``: mujoco, coacd) is needed here
only; :func:`require_physics` says how to install it when it is missing.

* The object: its convex hull when the mesh is convex (volume within ``convex_tolerance`` of its
  hull's), otherwise a CoACD convex decomposition, cached next to the mesh folder by the mesh's
  sha256 and the decomposition settings (a second run reads it back); mass from the volume at
  ``density`` with the true mesh's inertia about its centre of mass (the object frame's origin).
* The table (a plane at z = 0) and the gripper of :mod:`dexgen.hardware.gripper` (its jaws and palm,
at
  full opening): a hand body on three position-controlled world slide joints (gravity
  compensated; its orientation is the grasp's, set per trial) carrying two slide-joint fingers
  coupled to move symmetrically, each pushed closed by a force bounded at ``grip_force``.
* Contacts: condim 4 (sliding plus torsional friction), the state's mu on every geom, the labels'
  torsional coefficient gamma = 2/3 mu r (r the robust labels' finger radius), elliptic cones.
* A trial (:meth:`PhysicsScene.trial`): the object settles on the table in its pose (a rotation
  above ``unstable_deg`` marks the pose unstable — not a grasp failure); the grasp, given in the
  object frame, is re-posed on the settled object; the hand approaches along z_G from
  ``approach_dist`` back, closes, lifts ``lift_height``, shakes ``shake_amplitude`` at
  ``shake_frequency`` (vertically, then horizontally across the closing axis); held when the
  object rose at least ``success_lift`` and both pads still touch it.

MuJoCo is deterministic: the same inputs give the same trial, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from dexgen.common.transforms import pose_to_quaternion
from dexgen.hardware.gripper import GripperConfig
from dexgen.physics.model import (
    PROTOCOLS,
    PhysicsConfig,
    convex_parts,
    is_convex,
    mass_properties,
    matrix_wxyz,
    scene_xml,
)

__all__ = ["CACHE", "PROTOCOLS", "PhysicsConfig", "PhysicsScene", "TrialResult", "convex_parts",
           "is_convex", "mesh_folder_scene", "require_physics", "scene_xml"]

OBJECT, TABLE, HAND = 1, 2, 3
HAND_OBJECT, HAND_TABLE = 4 * OBJECT + HAND, 4 * TABLE + HAND
#: How close (m, per axis) the hand must come to the grasp pose before the jaws close.
REACH_TOLERANCE = 2e-4
#: Seconds between updates of the hand's target and looks at the contacts.
CONTROL_PERIOD = 0.004
#: The folder, inside a mesh folder, that caches its objects' convex decompositions.
CACHE = ".physics"
INSTALL_HINT = ("the physics check needs the optional extra 'physics' (MuJoCo and CoACD): "
                "pip install -e '.[physics]' (make install installs it)")


def require_physics():
    """The ``mujoco`` module, or an ImportError that says how to install the extra."""
    try:
        import coacd  # noqa: F401
        import mujoco
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from None
    return mujoco


@dataclass(frozen=True)
class TrialResult:
    """One physical grasp trial.

    held : the object rose >= success_lift and both pads touch it at the end;
    lifted : it had risen >= success_lift at the end of the lift (before the shake);
    approach_contact : the hand touched the object during the approach (before closing);
    approach_table : it touched the table during the approach (the label's collision check
        covers the object and the table at the grasp and along the approach);
    table_contact : the hand touched the table at any time;
    settle_deg : how far the object turned while settling; unstable : above ``unstable_deg``;
    slip : the object's displacement relative to the hand from closed to the end (m);
    rise : the object's final height above its settled height (m);
    closed_width : the jaws' opening once closed, before the lift (m; the gripper's opening
        when nothing stopped them).
    """

    held: bool
    lifted: bool
    approach_contact: bool
    approach_table: bool
    table_contact: bool
    settle_deg: float
    unstable: bool
    slip: float
    rise: float
    closed_width: float = float("nan")

    @property
    def strict(self) -> bool:
        """Success as the label claims it: held, and nothing touched on the way in."""
        return self.held and not (self.approach_contact or self.approach_table)

    def to_json(self) -> dict:
        d = {k: (bool(v) if isinstance(v, bool | np.bool_) else float(v))
             for k, v in asdict(self).items()}
        d["strict"] = self.strict
        return d


class PhysicsScene:
    """One object, the table and the gripper in MuJoCo; runs trials of grasps on the object.

    The model is built once per object; each trial resets the simulation (friction and the
    hand's orientation are set per trial), so trials do not depend on one another.
    """

    def __init__(self, mesh: trimesh.Trimesh, gripper: GripperConfig | None = None,
                 cfg: PhysicsConfig | None = None, cache_dir: str | Path | None = None,
                 key: str | None = None) -> None:
        self.mj = require_physics()
        self.cfg = (cfg or PhysicsConfig()).resolved()
        self.gripper = gripper or GripperConfig()
        self.mesh = mesh
        parts = convex_parts(mesh, self.cfg, cache_dir, key)
        self.parts = len(parts)
        mass, inertia = mass_properties(mesh, self.cfg.density)
        self.mass = mass
        self.model = self.mj.MjModel.from_xml_string(
            scene_xml(parts, mass, inertia, self.gripper, self.cfg))
        self.data = self.mj.MjData(self.model)
        m = self.model
        self._palm_body = m.body("palm").id
        self._obj_geoms = np.array([m.geom(f"obj{i}").id for i in range(len(parts))])
        self._table = m.geom("table").id
        self._pads = (m.geom("pad_l").id, m.geom("pad_r").id)
        self._hand_geoms = np.array([m.geom(n).id for n in ("palm", "pad_l", "pad_r")])
        self._contact_geoms = np.concatenate([self._obj_geoms, [self._table], self._hand_geoms])
        #: geom id -> group (0 other, 1 object, 2 table, 3 hand); a contact's pair code is
        #: 4 * min(group) + max(group)
        self._group = np.zeros(m.ngeom, dtype=np.int64)
        self._group[self._obj_geoms] = OBJECT
        self._group[self._table] = TABLE
        self._group[self._hand_geoms] = HAND
        self._obj_qpos = m.jnt_qposadr[m.joint("object").id]
        self._hand_qpos = np.array([m.jnt_qposadr[m.joint(f"hand_{a}").id] for a in "xyz"])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(n).id]
                                      for n in ("finger_l", "finger_r")])
        self._settled: dict[tuple, tuple[np.ndarray, float]] = {}

    # -- helpers --
    def _set_friction(self, mu: float) -> None:
        c = self.cfg
        torsion = c.torsion if c.torsion is not None else 2.0 / 3.0 * mu * c.finger_radius
        self.model.geom_friction[self._contact_geoms] = [mu, torsion, 0.0]

    def _contacts(self) -> np.ndarray:
        """(ncon, 2) geom ids of the current contacts."""
        d = self.data
        return np.asarray(d.contact.geom[:d.ncon]).reshape(-1, 2)

    def _touching(self, pairs: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether any contact joins a geom of ``a`` and one of ``b`` (id arrays)."""
        if not len(pairs):
            return False
        ia, ib = np.isin(pairs, a), np.isin(pairs, b)
        return bool(np.any((ia[:, 0] & ib[:, 1]) | (ia[:, 1] & ib[:, 0])))

    def _pair_codes(self) -> np.ndarray:
        """The pair code (4 min(group) + max(group)) of every current contact."""
        g = self._group[self._contacts()]
        return 4 * g.min(axis=1) + g.max(axis=1)

    def _object_pose(self) -> np.ndarray:
        q = self.data.qpos[self._obj_qpos:self._obj_qpos + 7]
        X = np.eye(4)
        X[:3, :3] = matrix_wxyz(q[3:])
        X[:3, 3] = q[:3]
        return X

    def _reset(self, mu: float, X_WO: np.ndarray) -> None:
        """A fresh simulation with friction ``mu`` and the object at rest at X_WO (4, 4)."""
        self.mj.mj_resetData(self.model, self.data)
        self._set_friction(mu)
        a = self._obj_qpos
        self.data.qpos[a:a + 7] = pose_to_quaternion(X_WO)

    def _park_hand(self) -> None:
        far = np.array([3.0, 3.0, 1.0])
        self.data.qpos[self._hand_qpos] = far
        self.data.ctrl[:3] = far

    def settle(self, X_WO: np.ndarray, mu: float) -> tuple[np.ndarray, float]:
        """The object released at X_WO (its lowest point put on the table) after
        ``settle_time``: (its pose (4, 4), the rotation it made in degrees); cached per pose."""
        key = (np.asarray(X_WO, np.float64).tobytes(), float(mu))
        if key in self._settled:
            return self._settled[key]
        X = np.array(X_WO, dtype=np.float64)
        p_W = self.mesh.vertices @ X[:3, :3].T + X[:3, 3]
        X[2, 3] -= p_W[:, 2].min()
        self._reset(mu, X)
        self._park_hand()
        self.mj.mj_forward(self.model, self.data)
        self.mj.mj_step(self.model, self.data, int(round(self.cfg.settle_time / self.cfg.timestep)))
        X_settled = self._object_pose()
        dR = X_settled[:3, :3] @ X[:3, :3].T
        angle = math.degrees(math.acos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
        self._settled[key] = (X_settled, angle)
        return X_settled, angle

    def trial(self, X_WO: np.ndarray, X_OG: np.ndarray, mu: float,
              frames: list | None = None) -> TrialResult:
        """Execute the grasp X_OG (4, 4; x_G closing, z_G approach, in the object frame) on the
        object released at X_WO (4, 4) with friction ``mu``. ``frames``, when a list, receives
        (phase, X_WO, X_WG, finger opening) snapshots for pictures."""
        c, mj, m, d = self.cfg, self.mj, self.model, self.data
        X_settled, settle_deg = self.settle(X_WO, mu)
        unstable = settle_deg > c.unstable_deg
        # the settled state again, with the hand put at the start of its approach
        self._reset(mu, X_settled)
        X_WG = X_settled @ np.asarray(X_OG, dtype=np.float64)
        m.body_quat[self._palm_body] = pose_to_quaternion(X_WG)[3:]
        approach = X_WG[:3, 2]
        start = X_WG[:3, 3] - c.approach_dist * approach
        d.qpos[self._hand_qpos] = start
        d.ctrl[:3] = start
        d.ctrl[3:5] = 0.0
        mj.mj_forward(m, d)
        z0 = X_settled[2, 3]
        obj, pads = self._obj_geoms, self._pads
        approach_contact = approach_table = table_contact = False
        dt = c.timestep

        def snap(phase: str) -> None:
            if frames is not None:
                X_H = np.eye(4)
                X_H[:3, :3] = X_WG[:3, :3]
                X_H[:3, 3] = d.qpos[self._hand_qpos]
                opening = self.gripper.max_width - float(np.sum(d.qpos[self._finger_qpos]))
                frames.append((phase, self._object_pose(), X_H, opening))

        chunk = max(1, int(round(CONTROL_PERIOD / dt)))

        def run(seconds: float, target=None, check_approach: bool = False,
                until_reached: bool = False) -> None:
            """Step ``seconds``, the hand's target updated and contacts looked at every
            ``CONTROL_PERIOD``; ``until_reached``: stop early once the hand is within
            ``REACH_TOLERANCE`` of its target (at most ``seconds``)."""
            nonlocal approach_contact, approach_table, table_contact
            n = max(1, int(round(seconds / (dt * chunk))))
            for i in range(n):
                if target is not None:
                    d.ctrl[:3] = target((i + 1) / n)
                mj.mj_step(m, d, chunk)
                if d.ncon:
                    codes = self._pair_codes()
                    on_table = bool(np.any(codes == HAND_TABLE))
                    table_contact |= on_table
                    if check_approach:
                        approach_contact |= bool(np.any(codes == HAND_OBJECT))
                        approach_table |= on_table
                if until_reached and np.max(np.abs(d.qpos[self._hand_qpos] - d.ctrl[:3])) < \
                        REACH_TOLERANCE:
                    break

        snap("approach")
        run(c.approach_dist / c.approach_speed, lambda s: start + s * c.approach_dist * approach,
            check_approach=True)
        # the position servo lags the moving target (about v kv / kp = 9 mm): the hand closes
        # only once it is at the grasp pose, so the grasp depth is the label's
        run(c.reach_time, check_approach=True, until_reached=True)
        snap("reached")
        d.ctrl[3:5] = self.gripper.max_width  # past closed: the force saturates at grip_force
        run(c.close_time)
        snap("closed")
        X_closed = self._object_pose()
        hand_closed = d.qpos[self._hand_qpos].copy()
        closed_width = self.gripper.max_width - float(np.sum(d.qpos[self._finger_qpos]))
        top = X_WG[:3, 3] + np.array([0.0, 0.0, c.lift_height])
        run(c.lift_height / c.lift_speed,
            lambda s: X_WG[:3, 3] + np.array([0.0, 0.0, s * c.lift_height]))
        lifted = self._object_pose()[2, 3] - z0 >= c.success_lift
        snap("lifted")
        across = np.cross([0.0, 0.0, 1.0], X_WG[:3, 0])
        norm = np.linalg.norm(across)
        across = across / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
        period = c.shake_cycles / c.shake_frequency
        for axis in (np.array([0.0, 0.0, 1.0]), across):
            run(period, lambda s, ax=axis: top + ax * c.shake_amplitude * math.sin(
                2 * math.pi * c.shake_cycles * s))
        d.ctrl[:3] = top
        run(c.hold_time)
        snap("shaken")
        X_end = self._object_pose()
        rise = float(X_end[2, 3] - z0)
        pairs = self._contacts()
        both = all(self._touching(pairs, np.array([p]), obj) for p in pads)
        # the object's displacement relative to the hand, from closed to the end
        moved = (X_end[:3, 3] - d.qpos[self._hand_qpos]) - (X_closed[:3, 3] - hand_closed)
        return TrialResult(held=bool(rise >= c.success_lift and both), lifted=bool(lifted),
                           approach_contact=bool(approach_contact),
                           approach_table=bool(approach_table),
                           table_contact=bool(table_contact), settle_deg=float(settle_deg),
                           unstable=bool(unstable), slip=float(np.linalg.norm(moved)), rise=rise,
                           closed_width=closed_width)

    def strict_outcomes(self, X_WO: np.ndarray, X_OG: np.ndarray, mu: float
                        ) -> tuple[np.ndarray | None, float]:
        """The strict outcomes (n,) bool of grasps X_OG (n, 4, 4; object frame) on the object
        released at X_WO (4, 4) with friction ``mu``, or None when the pose turns more than
        ``unstable_deg`` while settling (then nothing is executed); and that rotation (deg)."""
        settle_deg = self.settle(X_WO, mu)[1]
        if settle_deg > self.cfg.unstable_deg:
            return None, settle_deg
        return np.array([self.trial(X_WO, X, mu).strict for X in X_OG], bool), settle_deg


def mesh_folder_scene(mesh_dir: str | Path, mesh: trimesh.Trimesh, sha256: str,
                      gripper: GripperConfig | None = None,
                      cfg: PhysicsConfig | None = None) -> PhysicsScene:
    """The scene of one object of the mesh folder ``mesh_dir`` (its ``mesh``, file hash
    ``sha256``), the decomposition cached in ``mesh_dir/.physics`` (:data:`CACHE`)."""
    return PhysicsScene(mesh, gripper, cfg, Path(mesh_dir) / CACHE, sha256)
