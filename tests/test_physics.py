"""The MuJoCo grasp trials: obvious grasps, determinism, the decomposition cache, the extra."""

import sys

import numpy as np
import pytest
import trimesh
from extras import need

need("mujoco", "physics")
need("coacd", "physics")

from dexgen.common.transforms import make_pose  # noqa: E402
from dexgen.physics import trials as physics  # noqa: E402
from dexgen.physics.trials import PhysicsConfig, PhysicsScene, convex_parts, require_physics  # noqa: E402

DOWN = [0.0, 0.0, -1.0]


def grasp(center, axis, approach=DOWN):
    """X_OG of a grasp closing along ``axis`` through ``center``, approaching along
    ``approach`` (object frame = world frame here: the objects rest at X_WO = identity)."""
    x = np.asarray(axis, float) / np.linalg.norm(axis)
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    return make_pose(np.stack([x, np.cross(z, x), z], axis=1), np.asarray(center, float))


def resting(mesh):
    """X_WO putting a mesh's lowest point on the table."""
    return make_pose(np.eye(3), [0.0, 0.0, -mesh.vertices[:, 2].min()])


BOX = trimesh.creation.box((0.06, 0.03, 0.04))
CYLINDER = trimesh.creation.cylinder(radius=0.015, height=0.08, sections=32)
CYLINDER.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))


@pytest.mark.parametrize("force", [10.0, 20.0, 40.0])
def test_obvious_grasps_hold_and_obvious_bad_ones_fail(force):
    cfg = PhysicsConfig(grip_force=force)
    box = PhysicsScene(BOX, cfg=cfg)
    X = resting(BOX)
    good = [box.trial(X, grasp([0, 0, 0], [0, 1, 0]), 0.5),  # through the 3 cm faces' centres
            box.trial(X, grasp([0, 0, 0.005], [0, 1, 0]), 0.5)]
    cyl = PhysicsScene(CYLINDER, cfg=cfg)
    good.append(cyl.trial(resting(CYLINDER), grasp([0, 0, 0], [0, 1, 0]), 0.5))  # across
    for r in good:
        assert r.strict and r.lifted and not r.unstable, r
        assert r.rise > 0.1 and r.slip < 0.01
    bad = {"wider than the opening": box.trial(X, grasp([0, 0, 0], [1, 0, 0]), 0.5),
           "above the object": box.trial(X, grasp([0, 0, 0.06], [0, 1, 0]), 0.5),
           "a corner chord": box.trial(X, grasp([0.027, 0.0125, 0.0], [1, -1, 0]), 0.5)}
    for name, r in bad.items():
        assert not r.held, (name, r)
    assert bad["wider than the opening"].approach_contact
    assert bad["above the object"].rise < 0.01


def test_a_trial_is_deterministic():
    a = PhysicsScene(BOX).trial(resting(BOX), grasp([0.01, 0, 0], [0, 1, 0]), 0.4)
    b = PhysicsScene(BOX).trial(resting(BOX), grasp([0.01, 0, 0], [0, 1, 0]), 0.4)
    assert a == b


def test_a_tipping_pose_counts_as_unstable():
    tall = trimesh.creation.box((0.02, 0.02, 0.12))
    tilted = make_pose(trimesh.transformations.rotation_matrix(0.3, [1, 0, 0])[:3, :3],
                       [0, 0, 0.07])
    scene = PhysicsScene(tall)
    _, angle = scene.settle(tilted, 0.5)
    assert angle > 5.0
    assert scene.trial(tilted, grasp([0, 0, 0], [1, 0, 0]), 0.5).unstable
    _, upright = scene.settle(resting(tall), 0.5)
    assert upright < 1.0


def test_decomposition_is_cached_by_sha(tmp_path, monkeypatch):
    ell = trimesh.boolean.union([trimesh.creation.box((0.06, 0.02, 0.02)),
                                 trimesh.creation.box((0.02, 0.02, 0.06)).apply_translation(
                                     [0.02, 0, 0.03])], engine="manifold")
    assert not physics.is_convex(ell, 0.01) and physics.is_convex(BOX, 0.01)
    cfg = PhysicsConfig()
    first = convex_parts(ell, cfg, tmp_path, "abc123")
    assert len(first) >= 2 and len(list(tmp_path.glob("abc123-*.npz"))) == 1
    import coacd

    def no_second_run(*args, **kwargs):
        raise AssertionError("decomposed again")

    monkeypatch.setattr(coacd, "run_coacd", no_second_run)
    again = convex_parts(ell, cfg, tmp_path, "abc123")
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert len(convex_parts(BOX, cfg, tmp_path, "box")) == 1  # a convex mesh: its hull


def test_missing_extra_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r"pip install -e '\.\[physics\]'"):
        require_physics()


def test_agreement_table_by_hand():
    from dexgen.audit.physics_check import agreement_table

    label = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0, 0], bool)
    held = np.array([1, 1, 1, 0, 1, 0, 0, 0, 0, 0], bool)
    a = agreement_table(label, held, natural_rate=0.2)
    assert a["confusion"] == {"tp": 3, "fp": 1, "fn": 1, "tn": 5}
    assert a["agreement"]["value"] == pytest.approx(0.8)
    assert a["precision"]["value"] == pytest.approx(0.75)
    assert a["recall"]["value"] == pytest.approx(0.75)
    # at a 20 % positive share: 0.2 * 3/4 + 0.8 * 5/6 agree; of what holds, 0.15 / (0.15 +
    # 0.8 / 6) is labelled positive
    assert a["agreement_natural"] == pytest.approx(0.2 * 0.75 + 0.8 * 5 / 6)
    assert a["recall_natural"] == pytest.approx(0.15 / (0.15 + 0.8 / 6))
    lo, hi = a["agreement"]["ci95"]
    assert lo < 0.8 < hi


def test_physics_check_report_matches_its_trials(tmp_path):
    import json

    from dexgen.cli.main import main
    from dexgen.meshes.procedural import generate_meshes

    generate_meshes(tmp_path / "meshes", 2, seed=3, family="convex")
    assert main(["physics-check", str(tmp_path / "meshes"), "--out", str(tmp_path / "audit"),
                 "--objects", "2", "--grasps", "6", "--workers", "1",
                 "--protocol", "fast", "--perturbed", "2"]) == 0
    report = json.loads((tmp_path / "audit" / "report.json").read_text())
    trials = [t for o in json.loads((tmp_path / "audit" / "trials.json").read_text())["objects"]
              for t in o["trials"]]
    assert report["trials"] == len(trials) and 0 < len(trials) <= 12
    stable = [t for t in trials if not t["unstable"]]
    c = report["strict"]["confusion"]
    assert sum(c.values()) == len(stable)
    strict = [t["held"] and not (t["approach_contact"] or t["approach_table"]) for t in stable]
    assert strict == [t["strict"] for t in stable]
    assert c["tp"] == sum(t["label"] and s for t, s in zip(stable, strict))
    assert report["pushing_allowed"]["confusion"]["tp"] == sum(
        t["label"] and t["held"] for t in stable)
    # the perturbed executions: two per trial, summarised as rates of each label class
    assert all(len(t["perturbed_strict"]) == len(t["perturbed_held"]) == 2 for t in trials)
    assert all(h or not s for t in trials for h, s in zip(t["perturbed_held"],
                                                          t["perturbed_strict"]))
    rates = [np.mean(t["perturbed_held"]) for t in stable if t["label"]]
    if rates:
        assert report["perturbed"]["held"]["rate_positive"] == pytest.approx(np.mean(rates))
    for name in ("report.md", "audit.png", "trials.png"):
        assert (tmp_path / "audit" / name).stat().st_size > 0
    # no collision-free label had the hand touch the object or the table on the way in
    assert not any(t["collision_free"] and (t["approach_contact"] or t["approach_table"])
                   for t in trials)
    # a label change judged on the same trials: relabelling without a change gives the audit's
    # table, a threshold nothing passes leaves no positive label
    from dexgen.audit.labels import judge

    judged = judge(tmp_path / "audit", {"same": {}, "none": {"threshold": 1.0}})
    assert judged["same"]["confusion"] == judged["audit"]["confusion"] == c
    none = judged["none"]["confusion"]
    assert none["tp"] == none["fp"] == 0 and none["fn"] + none["tn"] == len(stable)


def test_settle_check_drops_poses_that_do_not_stand(tmp_path):
    import json

    from dexgen.cli.main import main
    from dexgen.physics.settle import NoStandingPose, settle_check_entry

    src = tmp_path / "src"
    src.mkdir()
    trimesh.creation.box((0.02, 0.03, 0.12)).export(src / "post.stl")
    assert main(["meshes", "import", str(src), str(tmp_path / "out"), "--settle-check"]) == 0
    entry = json.loads((tmp_path / "out" / "manifest.json").read_text())["meshes"][0]
    # a box's face poses all stand: every one kept, with its (small) settling rotation
    assert entry["unstable_poses"] == 0 and len(entry["settle_deg"]) == entry["num_stable_poses"]
    assert max(entry["settle_deg"]) < 1.0
    # a pose listed as stable that tips over (the post tilted 0.3 rad) is dropped
    tilted = make_pose(trimesh.transformations.rotation_matrix(0.3, [1, 0, 0])[:3, :3],
                       [0, 0, 0.07])
    bad = {**entry, "stable_poses": [entry["stable_poses"][0], tilted.tolist()],
           "stable_probabilities": [0.6, 0.4]}
    checked = settle_check_entry(bad, tmp_path / "out")
    assert checked["unstable_poses"] == 1 and checked["num_stable_poses"] == 1
    assert checked["stable_probabilities"] == [0.6]
    with pytest.raises(NoStandingPose, match="none of its 1 stable poses stands"):
        settle_check_entry({**bad, "stable_poses": [tilted.tolist()],
                            "stable_probabilities": [1.0]}, tmp_path / "out")


def test_the_jaws_close_at_the_grasp_pose():
    # the position servo lags a moving target; the hand must be at the grasp before closing
    X_OG = grasp([0.01, 0, 0.005], [0, 1, 0])
    frames = []
    PhysicsScene(BOX).trial(resting(BOX), X_OG, 0.5, frames)
    reached = {f[0]: f for f in frames}["reached"]
    X_WG = resting(BOX) @ X_OG
    assert np.linalg.norm(reached[2][:3, 3] - X_WG[:3, 3]) < 5e-4
