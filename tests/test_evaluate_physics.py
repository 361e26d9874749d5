"""The physical ruler of the evaluation: every policy's grasp and first-round candidates executed
in MuJoCo, the physical oracle, the report's physical headline, determinism over workers."""

import dataclasses
import json
import re
from pathlib import Path

import pytest
from extras import need

from gqcnn.eval_config import PHYSICS_CANDIDATES
from gqcnn.eval_report import NAMES, PHYSICAL_ORACLE, POLICIES
from gqcnn.evaluate import EvalConfig, evaluate
from gqcnn.evaluate_cmd import summary_lines
from gqcnn.policy import PolicyConfig

ROOT = Path(__file__).resolve().parents[1]
K = 4
ENTRY = {"successes", "trials", "success_rate", "ci95", "of_physical_oracle",
         "beyond_physical_oracle", "analytic_successes", "analytic_success_rate",
         "analytic_ci95", "no_grasp_rate", "no_grasp_graspable_rate", "seconds_median",
         "seconds_p95"}


@pytest.fixture(scope="module")
def physical_runs(smoke_model, tmp_path_factory):
    """The same small physical evaluation on 1 and on 2 workers: (report, trials, folder)."""
    need("mujoco", "physics")
    from dexgen.meshes.procedural import generate_meshes

    root = tmp_path_factory.mktemp("physical")
    generate_meshes(root / "heldout", 2, seed=9, family="convex")
    cfg = EvalConfig(trials=4, seed=3, ground_truth="physics", robust_samples=30,
                     physics_candidates=K, policy=PolicyConfig(num_gmm_samples=20, num_iters=1))
    runs = []
    for workers in (1, 2):
        out = root / f"w{workers}"
        report = evaluate(smoke_model, root / "heldout", out, cfg, workers=workers)
        runs.append((report, json.loads((out / "report.json").read_text())["trials"], out))
    return runs


def test_the_physical_candidates_default(smoke_model):
    assert EvalConfig().executed_candidates == 0  # the analytic ruler executes nothing
    assert EvalConfig(ground_truth="physics").executed_candidates == PHYSICS_CANDIDATES
    assert EvalConfig(ground_truth="both", physics_candidates=0).executed_candidates == 0
    with pytest.raises(ValueError, match="physics_candidates needs"):
        EvalConfig(physics_candidates=4)
    with pytest.raises(ValueError, match="ground_truth must be one of"):
        EvalConfig(ground_truth="mujoco")


def test_the_physical_oracle_is_any_executed_candidate_that_held(physical_runs):
    report, trials, _ = physical_runs[0]
    assert report["policies"].keys() == {*POLICIES, PHYSICAL_ORACLE}
    for t in trials:
        po = t[PHYSICAL_ORACLE]
        executed, held = set(po["executed"]), set(po["held"])
        assert held <= executed and len(executed) <= K + 3
        assert po["physics_success"] == bool(held)
        if held:  # its pick: a held candidate
            assert po["index"] in held and po["physics"]["strict"]
        for name in ("logistic", "random", "oracle"):  # the picks are executed candidates
            e = t[name]
            if e["found"]:
                assert e["index"] in executed
                assert e["physics_success"] == (e["index"] in held) == e["physics"]["strict"]
                assert not e["physics_success"] or po["physics_success"]
        for name in (*POLICIES, PHYSICAL_ORACLE):
            e = t[name]
            if e["physics_success"]:  # a success: a grasp, held, with a clean approach
                assert e["found"] and e["physics"]["held"]
                assert not (e["physics"]["approach_contact"] or e["physics"]["approach_table"])
            else:
                assert not e["found"] or not e["physics"]["strict"]
    ph = report["physical"]
    oracle = sum(t[PHYSICAL_ORACLE]["physics_success"] for t in trials)
    assert ph["policies"][PHYSICAL_ORACLE]["successes"] == oracle
    for name, e in ph["policies"].items():
        held = sum(t[name]["physics_success"] for t in trials)
        assert e["successes"] == held == report["policies"][name]["physics_successes"]
        assert e["analytic_successes"] == sum(t[name]["success"] for t in trials)
        assert e["of_physical_oracle"] == (pytest.approx(held / oracle) if oracle else None)
        assert e["beyond_physical_oracle"] == sum(
            t[name]["physics_success"] and not t[PHYSICAL_ORACLE]["physics_success"]
            for t in trials)
        lo, hi = e["ci95"]
        assert 0 <= lo <= e["success_rate"] <= hi <= 1
    assert ph["executed_candidates"] == sum(len(t[PHYSICAL_ORACLE]["executed"]) for t in trials)
    assert ph["physics_candidates"] == K and ph["analytic_robust_samples"] == 30
    rp = report["ranking_physics"]  # the random subsets, ranked against what holds
    assert set(rp["scores"]) == {"gqcnn", "logistic", "analytic"}
    assert rp["images"] <= 4 and rp["candidates"] <= K * rp["images"]
    assert rp["oracle_top1_success"] * rp["images"] <= oracle


def test_the_json_keys(physical_runs):
    report, _, _ = physical_runs[0]
    ph = report["physical"]
    assert set(ph) == {"ruler", "physics_candidates", "executed_candidates",
                       "analytic_robust_samples", "unstable_trials", "policies"}
    assert list(ph["policies"]) == [*POLICIES, PHYSICAL_ORACLE]
    for e in ph["policies"].values():
        assert set(e) == ENTRY
    assert report["ground_truth"] == "physics" and report["physics_candidates"] == K


def test_the_report_opens_with_the_physical_table(physical_runs):
    report, _, out = physical_runs[0]
    md = (out / "report.md").read_text().splitlines()
    tables = [i for i, line in enumerate(md) if line.startswith("| ")]
    head = md[tables[0]]
    assert head.startswith("| policy | plans that hold in MuJoCo (95 % CI) | of the physical "
                           "oracle | analytic success at 30 robust samples (95 % CI) | no grasp")
    ph = report["physical"]["policies"]
    rows = md[tables[0] + 2:tables[0] + 2 + len(ph)]
    for line, (name, e) in zip(rows, ph.items()):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == NAMES[name]
        assert cells[1].startswith(f"{e['success_rate']:.1%} ({e['successes']}/4;")
        assert cells[3].startswith(f"{e['analytic_success_rate']:.1%} "
                                   f"({e['analytic_successes']}/4;")
    # then the ranking against MuJoCo, then the analytic tables
    ranking = md.index(next(line for line in md if line.startswith("Against MuJoCo")))
    analytic = md.index("## The analytic ground truth (30 robust samples)")
    assert tables[0] < ranking < analytic
    # make evaluate prints the report's head: both physical tables, the analytic one not
    target = re.search(r"\nevaluate:\n((?:\t.*\n)+)", (ROOT / "Makefile").read_text()).group(1)
    assert "--ground-truth physics" in target and "--robust-samples 100" in target
    assert "--physics-candidates" in target
    n = int(re.search(r"head -(\d+)", target).group(1))
    shown = md[:n]
    assert shown[tables[0]] == head and all(r in shown for r in rows)
    assert md[ranking + 2].startswith("| score |")
    assert any(line.startswith("| analytic |") for line in shown)
    assert not any("## The analytic" in line for line in shown)
    # the command's summary: what holds first
    lines = summary_lines(report)
    assert lines[0].startswith("held in MuJoCo") and " holds " in lines[1]
    assert lines[1].index("holds") < lines[1].index("analytic")


def test_the_same_report_whatever_the_workers(physical_runs):
    def strip(trials, report):
        trials = json.loads(json.dumps(trials))
        for t in trials:
            for p in (*POLICIES, PHYSICAL_ORACLE):
                t[p].pop("seconds", None)
        report = json.loads(json.dumps(report))
        for p in (*report["policies"].values(), *report["physical"]["policies"].values()):
            p.pop("seconds_median"), p.pop("seconds_p95")
        for k in ("model", "meshes"):
            report.pop(k)
        return trials, report

    (a, ta, _), (b, tb, _) = physical_runs
    assert strip(ta, a) == strip(tb, b)


def test_only_the_policies_grasps_without_candidates(smoke_model, tmp_path):
    """physics_candidates 0: every policy's grasp still executed, no physical oracle and no
    ranking against MuJoCo."""
    need("mujoco", "physics")
    from dexgen.meshes.procedural import generate_meshes

    generate_meshes(tmp_path / "heldout", 1, seed=9, family="convex")
    cfg = dataclasses.replace(EvalConfig(trials=1, seed=3, ground_truth="both",
                                         physics_candidates=0),
                              policy=PolicyConfig(num_gmm_samples=20, num_iters=1))
    r = evaluate(smoke_model, tmp_path / "heldout", tmp_path / "ev", cfg)
    assert "ranking_physics" not in r and PHYSICAL_ORACLE not in r["policies"]
    assert r["physical"]["physics_candidates"] == 0
    assert all(e["of_physical_oracle"] is None for e in r["physical"]["policies"].values())
    md = (tmp_path / "ev" / "report.md").read_text()
    assert "no first-round candidates executed" in md and "plans that hold in MuJoCo" in md
