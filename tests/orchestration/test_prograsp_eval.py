"""The PROGrasp evaluation: the report math on hand-made rows, the presets, the smoke job end to
end through `ray job submit` on the cluster that `ela cluster up` started, and an interrupted job
resumed in the same MLflow run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from jobs import BIN, job_env, kill_after_stage, run_ok, submit_to_cluster
from mlflow.tracking import MlflowClient
from rich.console import Console

from ela.orchestration.prograsp.report import (
    accuracy,
    accuracy_table,
    answer_shares,
    answers_table,
    chosen_box,
    online_metrics,
    online_table,
    predicted,
    questions_needed,
    split_results,
    sweep,
)
from ela.orchestration.prograsp_eval import parse
from ela.platform.config import ConfigError
from ela.platform.store import RunStore
from ela.workers.prograsp.online import summarize

A, B, C = [0.0, 0.0, 10.0, 10.0], [20.0, 0.0, 30.0, 10.0], [40.0, 0.0, 50.0, 10.0]
NEAR_A = [0.0, 0.0, 10.0, 9.0]  # IoU 0.9 with A: counts at 0.5, not at 0.9 (strictly greater)


def _rows() -> list[dict]:
    """Two records whose target is A. VG prefers B, A-int prefers A; after round 2 VG agrees."""
    r1 = {"candidates": [B, A], "log_p_answer": [-5.0, -1.0], "log_p_region": [-0.1, -3.0], "random": 0}
    r2 = {"candidates": [B, A, C], "log_p_answer": [-5.0, -1.0, -9.0], "log_p_region": [-2.0, -0.2, -3.0],
          "random": 2}  # fmt: skip
    one = {"id": "a", "target": A, "silent": B, "gdh": A, "rounds": [r1, r2]}
    two = {"id": "b", "target": A, "silent": NEAR_A, "gdh": None,
           "rounds": [{**r1, "candidates": [B, NEAR_A]}, {**r2, "candidates": [B, NEAR_A, C]}]}  # fmt: skip
    return [one, two]


def test_methods_read_their_choice_off_the_traced_rounds() -> None:
    row = _rows()[0]
    assert chosen_box(row["rounds"][0], 0.0) == B  # LiteralGrasp: VG alone
    assert chosen_box(row["rounds"][0], 1.0) == A  # A-int-only
    assert chosen_box(row["rounds"][0], 0.9) == A  # 0.9·-1 + 0.1·-3 = -1.2 beats 0.9·-5 + 0.1·-0.1
    assert predicted(row, "LiteralGrasp", 1, 0.9) == B and predicted(row, "LiteralGrasp", 2, 0.9) == A
    assert predicted(row, "Random", 2, 0.9) == C and predicted(row, "SilentGrasp", 2, 0.9) == B
    assert predicted(row, "Upper bound", 1, 0.9) == A and predicted(_rows()[1], "GDH", 2, 0.9) is None


def test_accuracy_efficiency_and_the_sweep() -> None:
    rows = _rows()
    assert accuracy(rows, "PROGrasp", 1, 0.9) == {"acc@0.5": 1.0, "acc@0.9": 0.5, "n": 2.0}
    assert accuracy(rows, "LiteralGrasp", 1, 0.9)["acc@0.5"] == 0.0
    assert accuracy(rows, "GDH", 2, 0.9)["n"] == 1.0  # only the record with a dialog
    assert questions_needed(rows, "PROGrasp", 2, 0.9) == 1.0
    assert questions_needed(rows, "LiteralGrasp", 2, 0.9) == 2.0  # right only after round 2
    assert questions_needed(rows, "Random", 2, 0.9) == 2.0  # never right: counts T
    results = split_results(rows, 2, 0.9)
    assert set(results) == {
        "Random",
        "SilentGrasp",
        "GDH",
        "A-int-only",
        "LiteralGrasp",
        "PROGrasp",
        "Upper bound",
    }
    assert "questions" in results["PROGrasp"] and "questions" not in results["SilentGrasp"]
    s = sweep(rows, [0.0, 0.9], [1, 2])
    assert s["acc"] == {1: [0.0, 0.5], 2: [0.5, 0.5]} and s["upper"] == {1: 0.5, 2: 0.5}
    assert accuracy_table({"val": results}, "t").row_count == 7


def test_answer_shares_count_what_the_user_made_of_each_question() -> None:
    rows = _rows()
    answers = ["yes please", "sorry, which one do you mean?", "nope, I meant the red can", "hmm, which one?"]
    for rnd, answer in zip([rnd for row in rows for rnd in row["rounds"]], answers, strict=True):
        rnd["answer"] = answer
    assert answer_shares(rows) == {"yes": 0.25, "no": 0.25, "which": 0.5}
    assert answer_shares([]) == {"yes": 0.0, "no": 0.0, "which": 0.0}
    table = answers_table({"val": answer_shares(rows)})
    console = Console(record=True, width=120)
    console.print(table)
    assert "50%" in console.export_text() and table.row_count == 1


def test_presets_load_and_bad_keys_are_named() -> None:
    smoke = parse(["preset=smoke"])
    assert smoke.sizes.train == 24 and smoke.eval.rounds == 3 and smoke.preset == "smoke"
    paper = parse(["preset=paper", "lam=0.8"])
    assert paper.sizes.as_splits() == {"train": 400, "val": 100, "test-seen": 100, "test-unseen": 100,
                                       "test-cluttered": 100} and paper.lam == 0.8  # fmt: skip
    assert math.isclose(parse([]).lam, 0.9)
    with pytest.raises(ConfigError, match="no_such_key"):
        parse(["preset=smoke", "eval.no_such_key=1"])
    assert smoke.online.episodes == 2 and paper.online.episodes == 100 and paper.online.non_ambiguous == 0.4
    with pytest.raises(ConfigError, match="online.episodes=5: .* sizes.test_seen=4"):
        parse(["preset=smoke", "online.episodes=5"])
    with pytest.raises(ConfigError, match="online.non_ambiguous"):
        parse(["preset=smoke", "online.non_ambiguous=1.5"])


def test_online_table_splits_ambiguous_and_non_ambiguous_scenes() -> None:
    def episode(discovered: bool, success: bool, ambiguous: bool) -> dict:
        return {"discovered": discovered, "grasp_success": success, "questions": 3, "ambiguous": ambiguous}

    rows = [episode(True, True, True), episode(False, False, True), episode(True, False, False)]
    summary = summarize(rows)
    metrics = online_metrics(summary)
    assert metrics["episodes"] == 3 and math.isclose(metrics["discovery"], 2 / 3)
    assert math.isclose(metrics["grasp_success"], 1 / 3) and metrics["questions"] == 3.0
    assert metrics["ambiguous_episodes"] == 2 and metrics["ambiguous_discovery"] == 0.5
    assert metrics["non_ambiguous_discovery"] == 1.0 and metrics["non_ambiguous_grasp_success"] == 0.0
    console = Console(record=True, width=150)
    console.print(online_table({"PROGrasp": summary, "SilentGrasp": summarize(rows[:1])}, 3, 0.9))
    text = console.export_text()
    assert "Ambiguous (2)" in text and "Non-Ambiguous (1)" in text and "Total (3)" in text
    prograsp = next(line for line in text.splitlines() if "PROGrasp" in line)
    assert [c.strip() for c in prograsp.split("│")[2:5]] == ["50 / 50", "100 / 0", "67 / 33"]
    silent = next(line for line in text.splitlines() if "SilentGrasp" in line)
    assert [c.strip() for c in silent.split("│")[2:5]] == ["100 / 100", "-", "100 / 100"]


@pytest.mark.slow
def test_smoke_job_through_ray_job_submit(tmp_path: Path) -> None:
    home = tmp_path / "home"
    env = job_env(home, tmp_path)
    log = submit_to_cluster(["orchestration/prograsp_eval.py", "preset=smoke"], env, timeout=900)
    assert "Table 4.1" in log and "PROGrasp" in log and "Communicative efficiency" in log
    assert "Online grasping (Table 4.5)" in log
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("prograsp").experiment_id], max_results=500)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    pid = parents[0].info.run_id

    def children(run_id: str) -> dict:
        return {r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == run_id}

    stages = children(pid)
    splits = ("val", "test-seen", "test-unseen", "test-cluttered")
    assert {"data", "clip", "features", "train", "evaluate", "sweep", "online",
            *(f"eval-{s}" for s in splits)} <= set(stages)  # fmt: skip
    assert set(children(stages["train"].info.run_id)) == {"vg", "qgen", "aint"}
    val = children(stages["eval-val"].info.run_id)
    assert {"PROGrasp", "LiteralGrasp", "A-int-only", "SilentGrasp", "Random", "GDH", "Upper bound"} == set(
        val
    )
    test = children(stages["eval-test-seen"].info.run_id)
    assert "GDH" not in test and "PROGrasp" in test  # test splits have no ground-truth dialogs
    for method, run in val.items():
        m = run.data.metrics
        assert 0.0 <= m["acc_at_0.9"] <= m["acc_at_0.5"] <= 1.0 and m["n"] == 6
        if method in ("PROGrasp", "LiteralGrasp", "A-int-only", "Random"):
            assert 1.0 <= m["questions"] <= 3.0
    # the upper bound is at least every method that picks from the accumulated candidates
    for method in ("PROGrasp", "LiteralGrasp", "A-int-only", "Random"):
        assert val[method].data.metrics["acc_at_0.5"] <= val["Upper bound"].data.metrics["acc_at_0.5"]
    shares = [stages["eval-val"].data.metrics[f"answers_{k}"] for k in ("yes", "no", "which")]
    assert all(0.0 <= v <= 1.0 for v in shares) and sum(shares) <= 1.0 + 1e-9
    assert "How the simulated user took the questions" in log
    sweep_metrics = stages["sweep"].data.metrics
    assert {"acc_at_0.9_T1", "acc_at_0.9_T3", "upper_bound_T1", "upper_bound_T3"} <= set(sweep_metrics)
    assert sweep_metrics["upper_bound_T1"] <= sweep_metrics["upper_bound_T3"]  # R only grows
    artifacts = {a.path for a in client.list_artifacts(pid, "report")}
    assert "report/tables.txt" in artifacts
    sweep_art = {a.path for a in client.list_artifacts(stages["sweep"].info.run_id, "report")}
    assert "report/fig4_5_sweep.png" in sweep_art
    # Table 4.5: the three methods on the same 2 scenes (1 ambiguous, 1 reduced to one candidate)
    online = children(stages["online"].info.run_id)
    assert set(online) == {"SilentGrasp", "LiteralGrasp", "PROGrasp"}
    for method, run in online.items():
        m = run.data.metrics
        assert m["episodes"] == 2 and m["ambiguous_episodes"] == 1 and m["non_ambiguous_episodes"] == 1
        assert m["questions"] == (0.0 if method == "SilentGrasp" else 3.0)
        for key in ("discovery", "grasp_success", "ambiguous_discovery", "non_ambiguous_grasp_success"):
            assert 0.0 <= m[key] <= 1.0
    assert {"online_PROGrasp_discovery", "online_SilentGrasp_grasp_success"} <= set(parents[0].data.metrics)
    episodes = list(RunStore(pid, home=str(home)).iter_jsonl("online/episodes"))
    assert len(episodes) == 6 and sum(e["ambiguous"] for e in episodes) == 3
    online_art = {a.path for a in client.list_artifacts(stages["online"].info.run_id, "samples")}
    assert "samples/online.txt" in online_art


@pytest.mark.slow
def test_an_interrupted_job_resumes_in_the_same_run(tmp_path: Path) -> None:
    """SIGKILL the driver (and its in-process Ray) once the modules are trained, then resume it: the
    finished stages are skipped, the rest finish in the same MLflow run."""
    home = tmp_path / "home"
    env = job_env(home, tmp_path)
    cmd = [str(BIN / "python"), "orchestration/prograsp_eval.py", "preset=smoke"]
    state_file = kill_after_stage(cmd, env, home, "train", tmp_path / "first.log", timeout=600)
    assert state_file, (tmp_path / "first.log").read_text()[-3000:]
    run_id = state_file.parent.name
    before = json.loads(state_file.read_text())
    assert "train" in before and "online" not in before
    vg = Path(before["train"]["vg"])
    trained_at = vg.stat().st_mtime_ns

    log = run_ok([*cmd, f"resume={run_id}"], env, timeout=900)
    for stage in ("data", "clip", "features", "train"):
        assert f"{stage}: done earlier, skipped" in log
    assert "(resumed)" in log and "Online grasping (Table 4.5)" in log
    after = json.loads(state_file.read_text())
    assert {"evaluate", "eval-val", "sweep", "online"} <= set(after) and after["train"] == before["train"]
    assert vg.stat().st_mtime_ns == trained_at  # the modules were not trained again
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("prograsp").experiment_id], max_results=500)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert [p.info.run_id for p in parents] == [run_id] and parents[0].info.status == "FINISHED"
    stages = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == run_id]
    names = [r.info.run_name for r in stages]
    assert names.count("train") == 1 and names.count("data") == 1  # finished stages were not run again
    assert all(r.info.status == "FINISHED" for r in stages)
    online = next(r for r in stages if r.info.run_name == "online")
    methods = {r.info.run_name for r in runs if r.data.tags.get("mlflow.parentRunId") == online.info.run_id}
    assert methods == {"SilentGrasp", "LiteralGrasp", "PROGrasp"}
    assert len(list(RunStore(run_id, home=str(home)).iter_jsonl("online/episodes"))) == 6
    artifacts = {a.path for a in client.list_artifacts(run_id, "report")}
    assert "report/tables.txt" in artifacts
