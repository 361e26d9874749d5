"""The clutter-removal protocol: its accounting by hand on scripted policies, objects lost over the
workspace's edge, the quality threshold, rounds of a trained model and the ``gqcnn clutter``
command."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from extras import need
from heap_grasps import top_grasp


def _scripted(*grasps):
    """A clutter policy that plays ``grasps`` in turn, then finds none."""
    def policy(view):
        assert view.depth.shape == view.instance.shape == (480, 640)
        step = view.seed % 1000
        return grasps[step] if step < len(grasps) else None
    return policy


def _outcomes(r) -> list[tuple[int, bool]]:
    return [(s["object"], s["held"]) for s in r.steps]


def test_clutter_accounting_with_a_scripted_policy():
    """GSR and DR counted by hand: the script's grasps, their outcomes and how each round ends."""
    need("mujoco", "physics")
    from dexgen.common.transforms import make_pose
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.heap import HeapRenderer
    from gqcnn.clutter import clutter_round
    from gqcnn.clutter_report import rates

    boxes = [trimesh.creation.box(extents=[0.04, 0.06, 0.08]) for _ in range(2)]
    X_WO = np.array([make_pose(np.eye(3), [-0.03, 0.0, 0.04]),
                     make_pose(np.eye(3), [0.09, 0.0, 0.04])])
    X_WC = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.7])

    def render(meshes, X):
        return HeapRenderer(meshes, X).render(X_WC, Intrinsics())

    on_a, on_b, empty = top_grasp(-0.03, 0.06), top_grasp(0.09, 0.06), top_grasp(0.025, 0.06)
    # Empty air (judged on the nearest box, A: it fails), then box A held, then no grasp.
    r1 = clutter_round(boxes, X_WO, render, _scripted(empty, on_a))
    assert (r1.attempts, r1.successes, r1.ended, r1.lost) == (2, 1, "no grasp", 0)
    assert _outcomes(r1) == [(0, False), (0, True)]
    # Two failures in a row end the round.
    r2 = clutter_round(boxes, X_WO, render, _scripted(empty, empty, on_a))
    assert (r2.attempts, r2.successes, r2.ended) == (2, 0, "2 failures in a row")
    # Both boxes: A, then B (index 0 of what is left).
    r3 = clutter_round(boxes, X_WO, render, _scripted(on_a, on_b))
    assert (r3.attempts, r3.successes, r3.ended) == (2, 2, "cleared")
    assert _outcomes(r3) == [(0, True), (0, True)]
    total = rates([r1, r2, r3])
    assert (total["attempts"], total["successes"], total["placed"]) == (6, 3, 6)
    assert total["gsr"] == pytest.approx(0.5) and total["dr"] == pytest.approx(0.5)
    # A scoring policy's q is recorded per step (None for a policy without one).
    r4 = clutter_round(boxes, X_WO, render, _scripted((on_a, 0.75), (on_b, 0.25)))
    assert [s["q"] for s in r4.steps] == [0.75, 0.25] and r3.steps[0]["q"] is None


def test_threshold_rates_counted_by_hand():
    """Each round stops at its first attempt scored below the threshold."""
    from gqcnn.clutter_report import threshold_rates

    def step(q, held):
        return {"q": q, "held": held}

    table = [{"placed": 3, "steps": [step(0.9, True), step(0.6, False), step(0.8, True)]},
             {"placed": 2, "steps": [step(0.4, False), step(0.95, True)]}]
    none = threshold_rates(table, 0.0)
    assert (none["attempts"], none["successes"], none["placed"]) == (5, 3, 5)
    mid = threshold_rates(table, 0.7)  # round 1 stops before its 0.6; round 2 at once
    assert (mid["attempts"], mid["successes"]) == (1, 1)
    assert mid["gsr"] == pytest.approx(1.0) and mid["dr"] == pytest.approx(0.2)
    top = threshold_rates(table, 0.99)
    assert top["attempts"] == 0 and top["dr"] == 0.0 and top["gsr"] != top["gsr"]


def test_an_object_that_falls_out_of_the_workspace_is_lost():
    """A tall box tipping over the workspace's edge: once box A is lifted and the rest settle,
    it lies outside and leaves the round (lost, not removed by a grasp)."""
    need("mujoco", "physics")
    from dexgen.common.transforms import make_pose
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.heap import HeapRenderer
    from gqcnn.clutter import clutter_round
    from gqcnn.clutter_report import rates

    box = trimesh.creation.box(extents=[0.04, 0.06, 0.08])
    pole = trimesh.creation.box(extents=[0.02, 0.02, 0.20])
    tilt = trimesh.transformations.rotation_matrix(np.radians(15), [0, 1, 0])[:3, :3]
    X_WO = np.array([make_pose(np.eye(3), [-0.03, 0.0, 0.04]),
                     make_pose(tilt, [0.14, 0.0, 0.10])])
    X_WC = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.7])

    def render(meshes, X):
        return HeapRenderer(meshes, X).render(X_WC, Intrinsics())

    r = clutter_round([box, pole], X_WO, render, _scripted(top_grasp(-0.03, 0.06)))
    assert (r.attempts, r.successes, r.lost, r.ended) == (1, 1, 1, "cleared")
    assert rates([r])["dr"] == pytest.approx(0.5)


def _without_times(report: dict) -> dict:
    """A clutter report less what the clock decides (seconds, worker count)."""
    out = {k: v for k, v in report.items() if k not in ("seconds", "workers")}
    out["policies"] = {n: {k: v for k, v in p.items() if k != "plan_seconds_median"} | {
        "rounds_table": [r | {"steps": [{k: v for k, v in s.items() if k != "seconds"}
                                        for s in r["steps"]]} for r in p["rounds_table"]]}
        for n, p in report["policies"].items()}
    return out


def test_clutter_rounds_of_a_trained_model(convex_meshes, trained_model):
    """Two rounds on packed heaps of 3 objects per policy: the same heaps for every policy,
    the pooled rates the rounds' own sums, the oracle never failing, and the same report again
    for the same seed in two worker processes."""
    from dexgen.scene.heap import HeapConfig
    from gqcnn.clutter import POLICIES
    from gqcnn.clutter_run import run_clutter

    root, _ = convex_meshes
    scene = HeapConfig(kind="packed", objects=3)
    report, gallery = run_clutter(trained_model, root, scene, rounds=2, seed=0)
    assert set(report["policies"]) == set(POLICIES)
    for name, p in report["policies"].items():
        table = p["rounds_table"]
        assert [t["placed"] for t in table] == [t["placed"] for t in
                                                 report["policies"]["gqcnn"]["rounds_table"]]
        assert p["attempts"] == sum(t["attempts"] for t in table) >= p["successes"]
        assert p["dr"] == pytest.approx(p["successes"] / p["placed"])
        assert all(t["ended"] for t in table), name
        assert sum(p["outcomes"].values()) == p["attempts"]
        assert p["outcomes"]["held"] == p["successes"]
    oracle = report["policies"]["oracle"]
    assert oracle["successes"] == oracle["attempts"]  # it executes only what held in its copy
    assert 0 < len(gallery) == sum(len(t["steps"]) for t in
                                   report["policies"]["gqcnn"]["rounds_table"])
    again, _ = run_clutter(trained_model, root, scene, rounds=2, seed=0, workers=2)
    assert _without_times(again) == _without_times(report)
    # A threshold refuses what the report said it would: the rounds run again with min_q at
    # the median q of the GQ-CNN's attempts give the table's figures for that threshold.
    from gqcnn.clutter_report import scored_policies, threshold_rates

    assert scored_policies(report) == ["gqcnn"]
    qs = [s["q"] for t in report["policies"]["gqcnn"]["rounds_table"] for s in t["steps"]]
    tau = float(np.median(qs))
    refused, _ = run_clutter(trained_model, root, scene, rounds=2, seed=0, names=("gqcnn",),
                             min_q=tau)
    predicted = threshold_rates(report["policies"]["gqcnn"]["rounds_table"], tau)
    got = refused["policies"]["gqcnn"]
    assert (got["attempts"], got["successes"]) == (predicted["attempts"],
                                                   predicted["successes"])
    assert all(s["q"] >= tau for t in got["rounds_table"] for s in t["steps"])


def test_gqcnn_clutter_writes_its_report(convex_meshes, trained_model, tmp_path, capsys):
    import json

    from gqcnn.cli import main as gqcnn

    root, _ = convex_meshes
    out = tmp_path / "clutter"
    assert gqcnn(["clutter", str(trained_model), "--meshes", str(root), "--scene", "packed",
                  "--rounds", "1", "--objects", "2", "--policies", "gqcnn,random",
                  "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert set(report["policies"]) == {"gqcnn", "random"}
    for p in report["policies"].values():
        lo, hi = p["gsr_ci95"]
        assert lo <= p["gsr"] <= hi or p["attempts"] == 0
    text = (out / "report.md").read_text()
    assert "| gqcnn (CEM) |" in text and "| 0 | 2 |" in text and "How the attempts ended" in text
    assert (out / "rates.png").stat().st_size and (out / "gallery.png").stat().st_size
    assert (out / "thresholds.png").stat().st_size and "q ≥ 0.7: GSR / DR" in text
    assert "GSR" in capsys.readouterr().err
    assert gqcnn(["clutter", str(trained_model), "--meshes", str(tmp_path / "none")]) == 2
    assert gqcnn(["clutter", str(trained_model), "--meshes", str(root), "--policies",
                  "best"]) == 2
    assert "--policies" in capsys.readouterr().err
    assert gqcnn(["clutter", str(trained_model), "--meshes", str(root), "--min-q", "1.5"]) == 2
    assert "min_q must lie in [0, 1]" in capsys.readouterr().err


def test_clutter_refuses_the_models_training_objects(trained_model, smoke_dataset, capsys):
    from gqcnn.cli import main as gqcnn

    meshes = smoke_dataset[1]
    assert gqcnn(["clutter", str(trained_model), "--meshes", str(meshes), "--rounds", "1"]) == 2
    assert "refusing to clear heaps of" in capsys.readouterr().err
