"""The PROGrasp evaluation: the report math on hand-made rows, the presets, the smoke job end to
end through `ray job submit` on the cluster that `ela cluster up` started, and an interrupted job
resumed in the same MLflow run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from faults import assert_same_results, crash_after_stage, stop_in_stage
from jobs import BIN
from mlflow.tracking import MlflowClient
from rich.console import Console

from ela.orchestration.findings import JSON_NAME, MD_NAME, SEED_BOOTSTRAP
from ela.orchestration.prograsp.config import EVAL_SPLITS
from ela.orchestration.prograsp.findings import check_text, claim_ids, prograsp_findings
from ela.orchestration.prograsp.report import (
    EFFICIENCY,
    METHODS,
    ONLINE_NAMES,
    accuracy,
    accuracy_table,
    answer_shares,
    answers_table,
    chosen_box,
    online_metrics,
    online_outcomes,
    online_table,
    predicted,
    questions_needed,
    record_outcomes,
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
    one = {"id": "a", "target": A, "silent": B, "gdh": A, "random_proposal": C, "rounds": [r1, r2]}
    two = {"id": "b", "target": A, "silent": NEAR_A, "gdh": None, "random_proposal": A,
           "rounds": [{**r1, "candidates": [B, NEAR_A]}, {**r2, "candidates": [B, NEAR_A, C]}]}  # fmt: skip
    return [one, two]


def test_methods_read_their_choice_off_the_traced_rounds() -> None:
    row = _rows()[0]
    assert chosen_box(row["rounds"][0], 0.0) == B  # LiteralGrasp: VG alone
    assert chosen_box(row["rounds"][0], 1.0) == A  # A-int-only
    assert chosen_box(row["rounds"][0], 0.9) == A  # 0.9·-1 + 0.1·-3 = -1.2 beats 0.9·-5 + 0.1·-0.1
    assert predicted(row, "LiteralGrasp", 1, 0.9) == B and predicted(row, "LiteralGrasp", 2, 0.9) == A
    assert predicted(row, "Random candidate", 2, 0.9) == C and predicted(row, "SilentGrasp", 2, 0.9) == B
    assert predicted(row, "Random proposal", 2, 0.9) == C  # the image's box drawn by the evaluator
    older = {k: v for k, v in row.items() if k != "random_proposal"}  # a row from before the baseline
    assert predicted(older, "Random proposal", 2, 0.9) is None
    assert predicted(row, "Upper bound", 1, 0.9) == A and predicted(_rows()[1], "GDH", 2, 0.9) is None


def test_accuracy_efficiency_and_the_sweep() -> None:
    rows = _rows()
    assert accuracy(rows, "PROGrasp", 1, 0.9) == {"acc@0.5": 1.0, "acc@0.9": 0.5, "n": 2.0}
    assert accuracy(rows, "LiteralGrasp", 1, 0.9)["acc@0.5"] == 0.0
    assert accuracy(rows, "GDH", 2, 0.9)["n"] == 1.0  # only the record with a dialog
    assert questions_needed(rows, "PROGrasp", 2, 0.9) == 1.0
    assert questions_needed(rows, "LiteralGrasp", 2, 0.9) == 2.0  # right only after round 2
    assert questions_needed(rows, "Random candidate", 2, 0.9) == 2.0  # never right: counts T
    results = split_results(rows, 2, 0.9)
    assert set(results) == {
        "Random proposal",
        "Random candidate",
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
    assert accuracy_table({"val": results}, "t").row_count == 8
    assert results["Random proposal"]["acc@0.5"] == 0.5  # C misses, A hits


def test_per_record_outcomes_pair_every_method_on_the_same_records() -> None:
    rows = _rows()
    out = record_outcomes(rows[::-1], 2, 0.9)  # the shard order does not matter: records sort by id
    assert out["ids"] == ["a", "b"]
    assert out["hit"]["PROGrasp"] == [1, 1] and out["hit"]["LiteralGrasp"] == [1, 1]  # VG agrees in round 2
    assert record_outcomes(rows, 1, 0.9)["hit"]["LiteralGrasp"] == [0, 0]  # ... not in round 1
    assert out["hit"]["SilentGrasp"] == [0, 1] and out["hit"]["Random candidate"] == [0, 0]
    assert out["hit"]["Random proposal"] == [0, 1] and out["hit"]["Upper bound"] == [1, 1]
    assert "GDH" not in out["hit"]  # record b has no gold dialog: GDH does not pair on every record
    assert set(out["questions"]) == set(EFFICIENCY) and out["questions"]["LiteralGrasp"] == [2, 2]
    assert out["questions"]["PROGrasp"] == [1, 1]
    for method, hits in out["hit"].items():  # the same numbers as Table 4.1's
        assert np.mean(hits) == accuracy(rows, method, 2, 0.9)["acc@0.5"]
    assert set(record_outcomes(rows[:1], 2, 0.9)["hit"]) == set(METHODS)  # with a gold dialog: GDH too
    with pytest.raises(ValueError, match=r"record ids \['a'\] appear more than once"):
        record_outcomes([rows[0], rows[0]], 2, 0.9)


def test_online_outcomes_pair_methods_by_scene() -> None:
    def episode(index: int, method: str, discovered: bool, success: bool) -> dict:
        return {"index": index, "id": f"s{index}", "method": method, "discovered": discovered,
                "grasp_success": success}  # fmt: skip

    rows = [episode(1, m, True, m == "prograsp") for m in ONLINE_NAMES]
    rows += [episode(0, m, m != "silent", False) for m in ONLINE_NAMES]
    out = online_outcomes(rows)
    assert out["ids"] == ["s0", "s1"] and set(out["discovered"]) == set(ONLINE_NAMES.values())
    assert out["discovered"]["SilentGrasp"] == [0, 1] and out["discovered"]["PROGrasp"] == [1, 1]
    assert out["grasp_success"]["PROGrasp"] == [0, 1] and out["grasp_success"]["Random proposal"] == [0, 0]
    partial = online_outcomes([r for r in rows if not (r["index"] == 0 and r["method"] == "random")])
    assert "Random proposal" not in partial["discovered"]  # a method missing on a scene does not pair


def _outcomes(n: int, hits: dict[str, float], questions: dict[str, float], seed: int, gdh: bool) -> dict:
    """record_outcomes-shaped results of n records: each method hits with its rate, asks its mean."""
    rng = np.random.default_rng(seed)
    hit = {m: (rng.random(n) < hits.get(m, 0.3)).astype(int).tolist() for m in METHODS if gdh or m != "GDH"}
    ask = {m: np.clip(np.round(rng.normal(questions.get(m, 2.0), 0.3, n)), 1, 3).astype(int).tolist()
           for m in EFFICIENCY}  # fmt: skip
    return {"ids": [f"r{i}" for i in range(n)], "hit": hit, "questions": ask}


def _online(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    rates = {"SilentGrasp": 0.2, "LiteralGrasp": 0.5, "PROGrasp": 0.9, "Random proposal": 0.1}
    draw = lambda scale: {m: (rng.random(n) < r * scale).astype(int).tolist() for m, r in rates.items()}  # noqa: E731
    return {"ids": [f"s{i}" for i in range(n)], "discovered": draw(1.0), "grasp_success": draw(0.5)}


def test_the_findings_give_every_claim_its_row() -> None:
    strong = {"PROGrasp": 0.95, "LiteralGrasp": 0.5, "A-int-only": 0.4, "SilentGrasp": 0.1, "GDH": 0.6,
              "Random proposal": 0.05, "Random candidate": 0.2}  # fmt: skip
    fewer = {"PROGrasp": 1.0, "LiteralGrasp": 2.5}
    offline = {"val": [_outcomes(80, strong, fewer, 0, gdh=True)],
               "test-seen": [_outcomes(80, strong, fewer, 1, gdh=False)],
               "test-cluttered": [_outcomes(80, {}, {}, 2, gdh=False)]}  # fmt: skip
    check = {"ids": [str(i) for i in range(60)], "vg": {"hit": [1, 0, 1] * 20, "chance": [0.2] * 60},
             "aint": {"hit": [1, 0] * 30, "chance": [0.5] * 60}}  # fmt: skip
    reasons = {"test-unseen": "sizes.test_unseen=0: test-unseen not evaluated in this preset"}
    report = prograsp_findings(offline, [_online(60, 3)], [check], reasons, n_resamples=2000)
    rows = {r.claim.id: r for r in report.rows}
    assert list(rows) == claim_ids() and len(rows) == 55  # every claim, in every preset
    for split in EVAL_SPLITS:  # Table 4.1: two rows per split (PROGrasp > LiteralGrasp > SilentGrasp)
        want = [f"t4.1/{split}/prograsp-vs-literal", f"t4.1/{split}/literal-vs-silent",
                f"t4.1/{split}/prograsp-vs-aint-only", f"t4.4/{split}/prograsp-vs-literal"]  # fmt: skip
        assert set(want) <= set(rows)
    for cid in ("t4.1/val/prograsp-vs-literal", "t4.1/test-seen/literal-vs-silent",
                "t4.4/val/prograsp-vs-literal", "t4.5/discovery-prograsp-vs-silent",
                "baseline/val/gdh-vs-rand-prop", "baseline/test-seen/prograsp-vs-rand-cand",
                "check/vg-vs-chance"):  # fmt: skip
        assert rows[cid].verdict == "reproduced", cid
    questions = rows["t4.4/val/prograsp-vs-literal"]
    assert questions.claim.direction == -1 and questions.finding.effect < 0  # fewer questions reproduces
    assert rows["t4.1/val/prograsp-vs-literal"].test == "mcnemar" and questions.test == "permutation"
    assert rows["check/aint-vs-chance"].verdict == "inconclusive"  # 50% hits against 50% chance
    unseen = rows["t4.1/test-unseen/prograsp-vs-literal"]
    assert unseen.verdict == "missing" and unseen.reason == reasons["test-unseen"]
    assert rows["baseline/test-unseen/silent-vs-rand-prop"].reason == reasons["test-unseen"]
    # measured on the same records: n is the split's size, the means are the arms' hit rates
    val = rows["t4.1/val/prograsp-vs-literal"]
    hits = offline["val"][0]["hit"]
    assert val.finding.n == 80 and val.mean_a == np.mean(hits["PROGrasp"])
    assert val.mean_b == np.mean(hits["LiteralGrasp"])
    assert math.isclose(val.finding.effect, np.mean(hits["PROGrasp"]) - np.mean(hits["LiteralGrasp"]))
    # no online stage, no check: their rows stay, missing, with the reason
    bare = prograsp_findings(offline, None, None, {"online": "online.episodes=0: none"}, n_resamples=200)
    gone = {r.claim.id: r for r in bare.rows if r.verdict == "missing"}
    assert gone["t4.5/grasp-prograsp-vs-silent"].reason == "online.episodes=0: none"
    assert gone["check/vg-vs-chance"].reason == "no gold val rounds to check"
    assert "baseline/online/discovery/prograsp-vs-rand-prop" in gone
    # a method absent from the outcomes (rows written before the random proposal existed)
    old = {"val": [{**offline["val"][0], "hit": {k: v for k, v in hits.items() if k != "Random proposal"}}]}
    row = {r.claim.id: r for r in prograsp_findings(old, None, None, n_resamples=200).rows}
    assert row["baseline/val/prograsp-vs-rand-prop"].reason == "Random proposal: no hit on val in every seed"


def test_the_findings_pool_training_seeds(tmp_path) -> None:
    strong = {"PROGrasp": 0.9, "LiteralGrasp": 0.4}
    offline = {s: [_outcomes(50, strong, {}, k, gdh=s == "val") for k in range(3)] for s in EVAL_SPLITS}
    report = prograsp_findings(offline, [_online(30, k) for k in range(3)], None, n_resamples=1000)
    rows = {r.claim.id: r for r in report.rows}
    pooled = rows["t4.1/test-seen/prograsp-vs-literal"]
    assert pooled.test == SEED_BOOTSTRAP and pooled.finding.seeds == 3 and pooled.finding.n == 150
    assert pooled.verdict == "reproduced" and rows["t4.5/discovery-prograsp-vs-silent"].finding.seeds == 3
    json_path, md_path = report.write(tmp_path)
    assert json_path.endswith(JSON_NAME) and md_path.endswith(MD_NAME)
    saved = json.loads(Path(json_path).read_text())
    assert [r["id"] for r in saved["rows"]] == claim_ids() and saved["counts"]["missing"] == 2  # no check


def test_the_check_prints_each_module_beside_chance() -> None:
    check = {"ids": ["a#1", "a#2"], "vg": {"hit": [1, 0], "chance": [0.25, 0.25]},
             "aint": {"hit": [1, 1], "chance": [0.5, 0.5]}}  # fmt: skip
    lines = check_text(check, seed=4).splitlines()
    assert lines == [
        "check (seed 4): VG top-1 proposal = target: 50.0% (chance 25.0%) on 2 gold val rounds",
        "check (seed 4): A-int top candidate = target: 100.0% (chance 50.0%) on 2 gold val rounds",
    ]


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
    paper = parse(["preset=paper", "pragmatic.lam=0.8"])
    assert paper.sizes.as_splits() == {"train": 400, "val": 100, "test-seen": 100, "test-unseen": 100,
                                       "test-cluttered": 100} and paper.pragmatic.lam == 0.8  # fmt: skip
    assert math.isclose(parse([]).pragmatic.lam, 0.9)
    with pytest.raises(ConfigError, match="no_such_key"):
        parse(["preset=smoke", "eval.no_such_key=1"])
    assert smoke.online.episodes == 2 and paper.online.episodes == 100 and paper.online.non_ambiguous == 0.4
    default = parse([])
    assert all(default.sizes.as_splits()[s] >= 200 for s in EVAL_SPLITS) and default.seeds == 1
    assert parse(["preset=smoke", "seeds=3"]).seeds == 3
    two = parse(["preset=smoke", "pragmatic.rounds=2"])  # practice dialogs run T rounds, like the evaluation
    assert two.eval.rounds == two.train.practice.rounds == 2 and default.train.practice.rounds == 3
    with pytest.raises(ConfigError, match="seeds=0: expected an integer >= 1"):
        parse(["preset=smoke", "seeds=0"])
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
@pytest.mark.timeout(2400)  # an uninterrupted run, then three attempts of the faulty one, with two seeds
def test_smoke_job_through_a_fault_campaign_holds_what_an_uninterrupted_run_holds(
    tmp_path: Path, job_cluster
) -> None:
    """Issue 21, item 7. A feature task and a training task SIGKILLed as they run, then the driver
    SIGKILLed (with its in-process Ray) once the first seed's modules are trained; resumed through
    `ray job submit`, an offline and an online evaluator actor killed mid-shard, then `ray job stop` once
    the first seed's online episodes are done; resumed once more, the finished stages are skipped, the
    rest (the second training seed too) finish in the same MLflow run, which holds every stage, table and
    artifact of a whole job, with findings pooled over both seeds, and the same shards and metrics as an
    uninterrupted run."""
    driver = ["orchestration/prograsp_eval.py", "preset=smoke", "seeds=2"]
    clean = tmp_path / "clean"
    job_cluster.submit(driver, clean, 900)

    home = tmp_path / "home"
    env = job_cluster.env_for(home)
    tasks = ("encode_split", "train_module")  # Ray runs a killed task again
    cmd, log = [str(BIN / "python"), *driver], tmp_path / "first.log"
    state_file, before, killed, first = crash_after_stage(cmd, env, home, "train", log, *tasks)
    assert set(killed) == set(tasks), first[-3000:]
    run_id = state_file.parent.name
    assert "online" not in before
    vg = Path(before["train"]["vg"])
    trained_at = vg.stat().st_mtime_ns

    driver.append(f"resume={run_id}")
    evaluators = ("PrograspEvaluator", "PrograspOnlineEvaluator")
    killed, stopped = stop_in_stage(job_cluster, driver, home, "online", *evaluators)
    assert set(killed) == set(evaluators), stopped[-3000:]
    died = stopped.count("A worker died or was killed while executing a task")  # Ray restarts these actors
    assert died == 2 and "stopped by SIGTERM" in stopped, stopped[-3000:]
    assert MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db").get_run(run_id).info.status == "KILLED"
    assert "seed1/online" not in json.loads(state_file.read_text())  # stopped inside the second seed

    log = job_cluster.submit(driver, home, 900)
    assert "online: done earlier, skipped" in log
    for stage in ("data", "clip", "features", "train"):
        assert f"{stage}: done earlier, skipped" in log
    assert "(resumed)" in log
    after = json.loads(state_file.read_text())
    assert {"evaluate", "eval-val", "sweep", "online"} <= set(after) and after["train"] == before["train"]
    assert vg.stat().st_mtime_ns == trained_at  # the modules were not trained again
    seed1 = {"seed1", "seed1/train", "seed1/check", "seed1/evaluate", "seed1/eval-val", "seed1/online"}
    assert seed1 <= set(after) and Path(after["seed1/train"]["vg"]).parent.name == "seed1"  # its own modules
    assert "Table 4.1" in log and "PROGrasp" in log and "Communicative efficiency" in log
    assert "Online grasping (Table 4.5)" in log
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("prograsp").experiment_id], max_results=500)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert [p.info.run_id for p in parents] == [run_id] and parents[0].info.status == "FINISHED"
    pid = parents[0].info.run_id
    names = [r.info.run_name for r in runs if r.data.tags.get("mlflow.parentRunId") == pid]
    assert names.count("train") == 1 and names.count("data") == 1  # finished stages were not run again

    def children(run_id: str) -> dict:
        return {r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == run_id}

    stages = children(pid)
    splits = ("val", "test-seen", "test-unseen", "test-cluttered")
    assert {"data", "clip", "features", "train", "check", "evaluate", "sweep", "online",
            *(f"eval-{s}" for s in splits)} <= set(stages)  # fmt: skip
    modules = children(stages["train"].info.run_id)
    assert set(modules) == {"vg", "qgen", "aint"}
    for module, run in modules.items():  # issue 20: params, per-epoch loss and checkpoint of each module
        assert run.data.params["module"] == module
        curve = client.get_metric_history(run.info.run_id, "train/loss")
        assert [m.step for m in curve] == list(range(1, int(run.data.params["epochs"]) + 1))
        listed = client.list_artifacts(run.info.run_id, "checkpoints")
        assert [Path(a.path).name for a in listed] == [f"{module}.pt"]
        assert run.data.tags["mlflow.source.git.commit"]
    # the offline check before the evaluation: each module beside chance, logged and printed
    check = stages["check"].data.metrics
    assert check["rounds"] > 0 and 0.0 < check["vg_chance"] < 1.0 and 0.0 < check["aint_chance"] <= 1.0
    assert 0.0 <= check["vg_top1"] <= 1.0 and 0.0 <= check["aint_target"] <= 1.0
    said = first + stopped  # the first driver may finish the 0.4 s check before its SIGKILL lands
    assert "check (seed 0): VG top-1 proposal = target" in said and "check (seed 0): A-int" in said
    val = children(stages["eval-val"].info.run_id)
    assert set(val) == {"PROGrasp", "LiteralGrasp", "A-int-only", "SilentGrasp", "Random proposal",
                        "Random candidate", "GDH", "Upper bound"}  # fmt: skip
    test = children(stages["eval-test-seen"].info.run_id)
    assert "GDH" not in test and "PROGrasp" in test  # test splits have no ground-truth dialogs
    for method, run in val.items():
        m = run.data.metrics
        assert 0.0 <= m["acc_at_0.9"] <= m["acc_at_0.5"] <= 1.0 and m["n"] == 6
        if method in ("PROGrasp", "LiteralGrasp", "A-int-only", "Random candidate"):
            assert 1.0 <= m["questions"] <= 3.0
    # the upper bound is at least every method that picks from the accumulated candidates
    for method in ("PROGrasp", "LiteralGrasp", "A-int-only", "Random candidate"):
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
    # Table 4.5: the four methods on the same 2 scenes (1 ambiguous, 1 reduced to one candidate)
    online = children(stages["online"].info.run_id)
    assert set(online) == {"SilentGrasp", "LiteralGrasp", "PROGrasp", "Random proposal"}
    for method, run in online.items():
        m = run.data.metrics
        assert m["episodes"] == 2 and m["ambiguous_episodes"] == 1 and m["non_ambiguous_episodes"] == 1
        assert m["questions"] == (0.0 if method in ("SilentGrasp", "Random proposal") else 3.0)
        for key in ("discovery", "grasp_success", "ambiguous_discovery", "non_ambiguous_grasp_success"):
            assert 0.0 <= m[key] <= 1.0
    assert {"online_PROGrasp_discovery", "online_SilentGrasp_grasp_success"} <= set(parents[0].data.metrics)
    store = RunStore(pid, home=str(home))
    episodes = list(store.iter_jsonl("online/episodes"))
    assert len(episodes) == 8 and sum(e["ambiguous"] for e in episodes) == 4
    online_art = {a.path for a in client.list_artifacts(stages["online"].info.run_id, "samples")}
    assert "samples/online.txt" in online_art
    # per-unit outcomes: every method on the same records and scenes
    outcomes = store.read_json("outcomes/val.json")
    assert len(outcomes["ids"]) == 6 and set(outcomes["hit"]) == set(val)
    assert all(len(v) == 6 for v in outcomes["hit"].values())
    assert len(store.read_json("outcomes/online.json")["discovered"]["PROGrasp"]) == 2
    # the findings: every claim's row, measured, in the run directory and on the parent run
    findings = store.read_json(JSON_NAME)
    assert [r["id"] for r in findings["rows"]] == claim_ids() and findings["counts"]["missing"] == 0
    assert all(r["low"] <= r["high"] and r["n"] > 0 and 0.0 <= r["p_value"] <= 1.0 for r in findings["rows"])
    assert {"report/findings.json", "report/findings.md"} <= artifacts
    assert "finding/t4.1/val/prograsp-vs-literal/effect" in parents[0].data.metrics
    assert log.rindex("findings: prograsp") > log.rindex("[prograsp] finished:")  # the log ends with it
    # the second training seed: its own shards and outcomes, pooled with the first in every row
    assert len(list(store.iter_jsonl("online/seed1/episodes"))) == 8
    assert store.exists("outcomes/seed1/val.json")
    assert all(r["seeds"] == 2 and r["test"] == SEED_BOOTSTRAP for r in findings["rows"])
    assert_same_results(home, clean, "prograsp")


def test_the_job_pools_every_seeds_outcomes_and_says_what_is_missing(tmp_path: Path) -> None:
    """PrograspJob.findings on outcome files written as its stages write them (no Ray, no MLflow)."""
    from ela.orchestration.prograsp.stages import PrograspJob

    job = object.__new__(PrograspJob)  # only the config and the run store: what findings() reads
    job.cfg = parse(["preset=smoke", "seeds=2", "sizes.test_unseen=0"])
    job.store = RunStore("prograsp-findings", home=str(tmp_path))
    strong = {"PROGrasp": 0.9, "LiteralGrasp": 0.3}
    for k in range(2):
        for split in ("val", "test-seen", "test-cluttered"):
            outcomes = _outcomes(40, strong, {}, 10 * k + len(split), gdh=split == "val")
            job.store.write_json(f"outcomes/{job.prefix(k)}{split}.json", outcomes)
        job.store.write_json(f"outcomes/{job.prefix(k)}online.json", _online(20, k))
    job.store.write_json("outcomes/check.json", {"ids": ["a#1"], "vg": {"hit": [1], "chance": [0.2]},
                                                 "aint": {"hit": [0], "chance": [0.5]}})  # fmt: skip
    rows = {r.claim.id: r for r in job.findings().rows}
    assert list(rows) == claim_ids()
    assert rows["t4.1/test-seen/prograsp-vs-literal"].finding.seeds == 2  # both seeds pooled
    assert rows["t4.1/test-unseen/literal-vs-silent"].reason == (
        "sizes.test_unseen=0: test-unseen not evaluated in this preset"
    )
    assert "outcomes/seed1/check.json" in rows["check/vg-vs-chance"].reason  # seed 1's check is not there
    assert rows["t4.5/grasp-prograsp-vs-silent"].finding.n == 40
    job.cfg = parse(["preset=smoke", "online.episodes=0", "sizes.val=0"])
    rows = {r.claim.id: r for r in job.findings().rows}
    assert rows["t4.5/discovery-prograsp-vs-silent"].reason.startswith("online.episodes=0")
    assert rows["check/aint-vs-chance"].reason == "sizes.val=0: no gold val rounds to check"
    assert rows["t4.1/test-seen/prograsp-vs-literal"].finding.seeds == 1  # seeds=1: the first seed's files
