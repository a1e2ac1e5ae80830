"""The GST findings builder on constructed per-unit results: a row for every claim of chapter 3 (missing,
with its reason, where an arm was not run), the baselines' margins, pairing by (image_id, round), seeds
pooled, and the ablation and low-data arms read from other runs' report/units.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ela.orchestration.findings import JSON_NAME, SEED_BOOTSTRAP
from ela.orchestration.gst.findings import CLAIMS, UNITS, gst_findings, load_results, paired, teacher_margin
from ela.platform.store import RunStore
from ela.workers.gst.baselines import AnswerPrior, RandomRanking

DIALOGS, ROUNDS = 40, 5  # 200 paired units
SETTINGS = {"n_resamples": 2_000}
CONFIG = {"ppl": True, "mcr": True, "iir": True, "tau": 50.0, "gold_fraction": 0.3, "iterations": 2,
          "seed": 0, "seeds": 1, "epsilons": [0.1]}  # fmt: skip


def _units(ndcg: np.ndarray, rank: np.ndarray) -> dict:
    keys = [(1000 + i, t) for i in range(DIALOGS) for t in range(1, ROUNDS + 1)]
    return {"image_id": [i for i, _ in keys], "round": [t for _, t in keys],
            "rank": [int(r) for r in rank], "ndcg": [float(v) for v in ndcg]}  # fmt: skip


def _seed(seed: int = 0, gain: float = 0.05) -> dict:
    """One training seed: every student ``gain`` NDCG above the teacher (ranks 2 better), the teacher's
    FGSM drop 0.3 and the last student's 0.1, the filter's kept answers right 80%, dropped 25%."""
    gen = np.random.default_rng(seed)
    n = DIALOGS * ROUNDS
    base, rank = gen.uniform(0.2, 0.7, n), gen.integers(3, 30, n)
    teacher = _units(base, rank)
    evals = {"teacher": teacher}
    for it in (1, 2):
        evals[f"student-iter{it}"] = _units(base + gain + gen.normal(0, 0.02, n), rank - 2)
    robustness = {}
    for name, u in evals.items():
        drop = (0.3 if name == "teacher" else 0.1) + gen.normal(0, 0.02, n)
        robustness[name] = {"image_id": u["image_id"], "round": u["round"], "clean": u["ndcg"],
                            "fgsm_0.1": (np.array(u["ndcg"]) - drop).tolist()}  # fmt: skip
    silver = {"kept_right": 80, "kept_judged": 100, "dropped_right": 10, "dropped_judged": 40}
    judge = {"judged": 100, "win": 0.4, "lose": 0.1, "tie": 0.5, "first_right": 40, "second_right": 70}
    return {"eval": evals, "robustness": robustness, "silver": silver, "judge": judge}


def _run(seeds: int = 1, gain: float = 0.05, **config) -> dict:
    return {"config": {**CONFIG, "seeds": seeds, **config}, "seeds": [_seed(s, gain) for s in range(seeds)]}


def _baselines(run: dict) -> dict:
    teacher = run["seeds"][0]["eval"]["teacher"]
    prior = _units(np.array(teacher["ndcg"]) - 0.1, np.array(teacher["rank"]) + 5)
    return {
        "prior": prior,
        "random": _units(np.full(DIALOGS * ROUNDS, 0.05), np.full(DIALOGS * ROUNDS, 50)),
    }


def _rows(report) -> dict:
    return {r.claim.id: r for r in report.rows}


def test_every_claim_has_a_row_and_absent_arms_say_why():
    run = _run()
    rows = _rows(gst_findings(run, _baselines(run), **SETTINGS))
    assert set(CLAIMS) <= set(rows)
    for id in ("t3.2/ndcg", "t3.2/mrr", "fig3.3/fgsm", "t3.5/judge", "s3.3/ppl-filter"):
        assert rows[id].verdict == "reproduced", id
    assert rows["t3.2/ndcg"].finding.n == DIALOGS * ROUNDS
    assert rows["t3.2/ndcg"].finding.effect == pytest.approx(0.05, abs=0.005)
    assert rows["t3.2/mrr"].mean_a > rows["t3.2/mrr"].mean_b
    # the last iteration's student against the teacher (Table 3.2, iteration 3)
    for id in ("t3.2/iter-ndcg", "t3.2/iter-mrr"):
        assert rows[id].verdict == "reproduced" and rows[id].claim.arm_a == "student-iter2", id
    assert rows["t3.2/iter-ndcg"].finding.effect == pytest.approx(0.05, abs=0.005)
    fgsm = rows["fig3.3/fgsm"]
    assert fgsm.claim.arm_a == "student-iter2" and fgsm.finding.effect == pytest.approx(-0.2, abs=0.01)
    judge = rows["t3.5/judge"]  # 40 wins, 10 losses: McNemar on the 50 discordant answers
    assert judge.test == "mcnemar" and (judge.mean_a, judge.mean_b) == (0.7, 0.4)
    ppl = rows["s3.3/ppl-filter"]  # two different sets of answers: unpaired
    assert ppl.test == "unpaired-permutation" and ppl.finding.n == 140 and ppl.mean_a == 0.8
    for id in ("t3.2/no-ppl", "t3.2/no-mcr", "t3.2/no-iir", "t3.3/low-data"):
        assert rows[id].verdict == "missing" and rows[id].reason, id
    assert "findings.no_ppl" in rows["t3.2/no-ppl"].reason and "gold_fraction" in rows["t3.3/low-data"].reason
    # every model's margin over both baselines, on NDCG and MRR
    for model in ("teacher", "student-iter1", "student-iter2"):
        for name in ("prior", "random"):
            for metric in ("ndcg", "mrr"):
                row = rows[f"baseline/{model}/{name}/{metric}"]
                assert row.claim.kind == "baseline" and row.verdict == "reproduced"
    assert rows["baseline/teacher/prior/ndcg"].finding.effect == pytest.approx(0.1)


def test_rows_are_missing_when_the_run_lacks_the_arm():
    run = _run(iterations=0, ppl=False)
    for s in run["seeds"]:
        s["eval"] = {"teacher": s["eval"]["teacher"]}
        s["robustness"], s["silver"], s["judge"] = None, None, None
    rows = _rows(gst_findings(run, None, ablations={"no-mcr": "not in this sweep"}, **SETTINGS))
    assert set(CLAIMS) <= set(rows) and all(r.verdict == "missing" for r in rows.values())
    assert "student-iter1 not evaluated" in rows["t3.2/ndcg"].reason
    assert rows["t3.2/no-mcr"].reason == "not in this sweep"
    assert "robustness=false" in rows["fig3.3/fgsm"].reason
    assert rows["baseline/teacher/random/ndcg"].reason == "the random baseline was not scored"
    no_attack = _run()
    no_attack["config"]["epsilons"] = [0.05]
    for s in no_attack["seeds"]:
        s["robustness"] = {
            m: {k: v for k, v in u.items() if k != "fgsm_0.1"} for m, u in s["robustness"].items()
        }
    assert (
        "no FGSM attack at eps 0.1" in _rows(gst_findings(no_attack, None, **SETTINGS))["fig3.3/fgsm"].reason
    )
    kept_all = _run()
    kept_all["seeds"][0]["silver"] |= {"dropped_right": 0, "dropped_judged": 0}
    reason = _rows(gst_findings(kept_all, None, **SETTINGS))["s3.3/ppl-filter"].reason
    assert reason == "the filter dropped none of the judged answers (tau=50)"


def test_ablation_and_low_data_arms_come_from_other_runs():
    run = _run()
    no_ppl = _run(ppl=False, gain=0.0)  # its students no better than the teacher: the full one wins
    wrong = _run(mcr=False, gold_fraction=0.1)
    other = _run(gold_fraction=0.05, gain=0.15)  # less gold, a larger gain
    report = gst_findings(run, None, ablations={"no-ppl": no_ppl, "no-mcr": wrong, "no-iir": run},
                          regime=other, **SETTINGS)  # fmt: skip
    rows = _rows(report)
    assert rows["t3.2/no-ppl"].verdict == "reproduced" and rows["t3.2/no-ppl"].finding.effect > 0.04
    assert rows["t3.2/no-mcr"].reason == "the no-mcr run differs in gold_fraction as well as mcr"
    assert (
        rows["t3.2/no-iir"].reason == "the no-iir run has iir=true; it must turn IIR off (iir.enabled=false)"
    )
    low = rows["t3.3/low-data"]
    assert (low.claim.arm_a, low.claim.arm_b) == ("gain, 5% gold", "gain, 30% gold")
    assert low.verdict == "reproduced" and low.finding.effect == pytest.approx(0.10, abs=0.01)
    same = _rows(gst_findings(run, None, regime=_run(), **SETTINGS))["t3.3/low-data"]
    assert same.verdict == "missing" and "same gold_fraction" in same.reason
    itself = _rows(gst_findings(no_ppl, None, ablations={"no-ppl": run}, **SETTINGS))["t3.2/no-ppl"]
    assert "itself the no-ppl arm" in itself.reason


def test_seeds_are_pooled_in_every_paired_row():
    run = _run(seeds=3)
    rows = _rows(gst_findings(run, _baselines(run), **SETTINGS))
    for id in ("t3.2/ndcg", "fig3.3/fgsm", "t3.5/judge", "baseline/student-iter1/random/ndcg"):
        assert rows[id].test == SEED_BOOTSTRAP and rows[id].finding.seeds == 3, id
    assert rows["t3.2/ndcg"].finding.n == 3 * DIALOGS * ROUNDS
    assert rows["s3.3/ppl-filter"].finding.n == 3 * 140  # unpaired: the seeds' answers pooled


def _toy_dialogs(n: int, seed: int) -> list[dict]:
    """Dialogs of 3 rounds asking a thing's colour; 100 options: the 3 colour answers and fillers."""
    rng, colors = np.random.default_rng(seed), ["red", "green", "blue"]
    dialogs = []
    for i in range(n):
        rounds = []
        for thing in ("mug", "bowl", "apple"):
            options = [f"it is {c}" for c in colors] + [f"option {k}" for k in range(97)]
            options = [options[k] for k in rng.permutation(100)]
            answer = f"it is {colors[rng.integers(3)]}"
            rounds.append({"question": f"what color is the {thing} ?", "answer": answer, "options": options,
                           "gt_index": options.index(answer)})  # fmt: skip
        dialogs.append({"image_id": i, "caption": "a table", "rounds": rounds})
    return dialogs


def test_paired_aligns_rounds_by_image_and_round():
    train, val = _toy_dialogs(30, seed=0), _toy_dialogs(6, seed=4)
    dense = {d["image_id"]: [{"round_id": t + 1, "relevance": [float(o == r["answer"]) for o in r["options"]]}
                             for t, r in enumerate(d["rounds"]) if t != 1] for d in val}  # fmt: skip
    prior = AnswerPrior(train).evaluate(val, dense)["units"]
    chance = RandomRanking(seed=0).evaluate(val[::-1], dense)["units"]  # the same rounds, another order
    a, b = paired(prior, chance, "mrr")
    assert a.shape == b.shape == (18,) and list(a) == [1 / r for r in prior["rank"]]
    ranks = dict(zip(zip(chance["image_id"], chance["round"], strict=True), chance["rank"], strict=True))
    keys = list(zip(prior["image_id"], prior["round"], strict=True))
    assert list(b) == [1 / ranks[k] for k in keys]
    a, b = paired(prior, chance, "ndcg")  # only the annotated rounds (round 2 of each dialog is not)
    assert a.shape == (12,) and list(a) == [v for v in prior["ndcg"] if v is not None]
    margin = teacher_margin(prior, chance, n_resamples=500)
    assert margin.claim.id == "baseline/teacher/prior/ndcg" and margin.finding.n == 12
    with pytest.raises(ValueError, match="share no"):
        paired(prior, {**chance, "image_id": [i + 99 for i in chance["image_id"]]}, "mrr")


def test_the_report_file_has_every_claim_and_other_runs_load_by_id(tmp_path, monkeypatch):
    monkeypatch.setenv("ELA_HOME", str(tmp_path / "home"))
    run = _run()
    store = RunStore("abc123")
    store.write_json(UNITS, _run(ppl=False, gain=0.0))
    assert load_results("abc123", "findings.no_ppl", "ppl=false")["config"]["ppl"] is False
    assert load_results("", "findings.no_ppl", "ppl=false") == (
        "not run: set findings.no_ppl=<run id> of this job with ppl=false, or run the arm in this job "
        "(sweep.*)"
    )
    assert "no report/units.json" in load_results("zzz999", "findings.regime", "another gold_fraction")
    assert "findings.regime=../x" in load_results("../x", "findings.regime", "another gold_fraction")
    report = gst_findings(
        run, _baselines(run), ablations={"no-ppl": load_results("abc123", "k", "w")}, **SETTINGS
    )
    report.write(store)
    written = json.loads((tmp_path / "home" / "runs" / "abc123" / JSON_NAME).read_text())
    ids = {row["id"] for row in written["rows"]}
    assert set(CLAIMS) <= ids and len(ids) == len(CLAIMS) + 3 * 2 * 2 + 1  # and the image row
    assert {row["verdict"] for row in written["rows"] if row["id"] == "t3.2/no-ppl"} == {"reproduced"}


def test_ndcg_by_question_kind_averages_the_annotated_rounds_of_each_kind():
    from ela.orchestration.gst.report import kind_ndcg

    units = {"teacher": {"image_id": [1, 1, 2, 2], "round": [1, 2, 1, 2], "ndcg": [0.5, None, 1.0, 0.25]}}
    kinds = {(1, 1): "color", (1, 2): "table", (2, 1): "color"}  # (2, 2) is none of SimDial's forms
    means = kind_ndcg(units, kinds)["teacher"]
    assert means == {"color": 0.75, "other": 0.25, "all": pytest.approx(1.75 / 3)}


def test_the_image_row_pairs_the_teacher_with_itself_on_other_images():
    run = _run()
    teacher = run["seeds"][0]["eval"]["teacher"]
    rows = _rows(gst_findings(run, _baselines(run), **SETTINGS))  # a run from before the row
    assert rows["baseline/teacher/other-image/ndcg"].verdict == "missing"
    assert "other images' regions" in rows["baseline/teacher/other-image/ndcg"].reason
    run["seeds"][0]["other_image"] = {**teacher, "ndcg": (np.array(teacher["ndcg"]) - 0.05).tolist()}
    row = _rows(gst_findings(run, _baselines(run), **SETTINGS))["baseline/teacher/other-image/ndcg"]
    assert row.verdict == "reproduced" and row.finding.n == DIALOGS * ROUNDS
    assert row.finding.effect == pytest.approx(0.05)


def test_arms_from_a_run_whose_decoders_differ_are_missing():
    run = _run(copy=True)
    older = {
        "ablations": {"no-ppl": _run(ppl=False)},
        "regime": _run(gold_fraction=0.1),
    }  # no "copy": before it
    rows = _rows(gst_findings(run, _baselines(run), **older, **SETTINGS))
    for id in ("t3.2/no-ppl", "t3.3/low-data"):
        assert rows[id].verdict == "missing" and "dialog.copy" in rows[id].reason, id
    same = {"ablations": {"no-ppl": _run(ppl=False, copy=True)}, "regime": _run(gold_fraction=0.1, copy=True)}
    rows = _rows(gst_findings(run, _baselines(run), **same, **SETTINGS))
    assert rows["t3.2/no-ppl"].verdict != "missing" and rows["t3.3/low-data"].verdict != "missing"
