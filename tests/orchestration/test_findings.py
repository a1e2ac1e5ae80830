"""The findings report: rows and verdicts on constructed paired data, the files it writes, and what it
logs to a real MLflow sqlite store (read back with MlflowClient)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from mlflow.tracking import MlflowClient

from ela.models.stats import compare, compare_seeds, mcnemar_exact
from ela.orchestration.findings import (
    JSON_NAME,
    MD_NAME,
    SEED_BOOTSTRAP,
    Claim,
    FindingsReport,
    baseline_margin,
    evaluate,
    missing,
)
from ela.platform.store import RunStore
from ela.platform.tracking import Tracker, tracking_uri

N = 200  # evaluation units per arm


def _claim(id: str = "t3.2/ndcg", direction: int = 1, test: str = "permutation") -> Claim:
    return Claim(id, "the student beats the teacher on NDCG", "Table 3.2: NDCG 56.9 vs 55.4",
                 "student-1", "teacher", "NDCG", direction, test)  # fmt: skip


def _arms(shift: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Paired per-unit scores: a unit-level base shared by both arms, arm A shifted by ``shift``."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(0.2, 0.8, N)
    return base + shift + rng.normal(0, 0.02, N), base


def _report() -> FindingsReport:
    """A report with every kind of row: reproduced, contradicted, inconclusive, missing, a baseline."""
    a, b = _arms(0.05)
    report = FindingsReport("gst")
    report.evaluate(_claim("t3.2/ndcg"), a, b)
    report.evaluate(_claim("t3.2/mrr"), b, a)
    report.evaluate(Claim("ablation/ppl", "removing PPL costs NDCG", "ablation table: 56.9 vs 55.8",
                          "GST", "GST-no-PPL", "NDCG"), a, None, reason="not in preset smoke")  # fmt: skip
    noise = np.tile([0.1, -0.1], N // 2)  # symmetric: mean difference exactly 0
    report.evaluate(_claim("fig3.3/fgsm", direction=-1), b + noise, b)
    report.add(baseline_margin("baseline/answer-prior", "teacher", "answer prior", "NDCG", a, b - 0.1))
    return report


# ------------------------------------------------------------------------------- rows and verdicts


def test_clear_effect_is_reproduced_and_matches_compare() -> None:
    a, b = _arms(0.05)
    row = evaluate(_claim(), a, b)
    expected = compare(a, b, 1)
    assert row.verdict == "reproduced" and row.finding == expected
    assert row.finding.effect == pytest.approx(0.05, abs=0.005) and row.finding.low > 0
    assert row.mean_a == pytest.approx(a.mean()) and row.mean_b == pytest.approx(b.mean())
    d = row.to_dict()
    assert d["id"] == "t3.2/ndcg" and d["arm_a"] == "student-1" and d["arm_b"] == "teacher"
    assert d["reference"] == "Table 3.2: NDCG 56.9 vs 55.4" and d["metric"] == "NDCG"
    assert d["n"] == N and d["seeds"] == 1 and d["test"] == "permutation" and d["reason"] == ""
    assert (d["effect"], d["low"], d["high"], d["p_value"]) == (
        expected.effect, expected.low, expected.high, expected.p_value
    )  # fmt: skip


def test_reversed_effect_is_contradicted_and_direction_minus_one_reproduces_it() -> None:
    a, b = _arms(-0.05)
    assert evaluate(_claim(), a, b).verdict == "contradicted"
    row = evaluate(_claim(direction=-1), a, b)  # e.g. "fewer questions": A < B is the claim
    assert row.verdict == "reproduced" and row.finding.high < 0


def test_noise_is_inconclusive() -> None:
    _, b = _arms(0.0)
    row = evaluate(_claim(), b + np.tile([0.1, -0.1], N // 2), b)
    assert row.verdict == "inconclusive"
    assert row.finding.low < 0 < row.finding.high and row.finding.p_value > 0.5


def test_paired_binary_outcomes_use_mcnemar() -> None:
    a = np.r_[np.ones(40), np.zeros(10), np.ones(30), np.zeros(20)]  # 40 wins, 10 losses, 50 ties
    b = np.r_[np.zeros(40), np.ones(10), np.ones(30), np.zeros(20)]
    row = evaluate(_claim("t4.5/grasp", test="mcnemar"), a, b)
    assert row.test == "mcnemar" and row.verdict == "reproduced"
    assert row.finding.p_value == mcnemar_exact(a, b).p_value
    assert row.finding.effect == pytest.approx(0.3)
    with pytest.raises(ValueError, match="t4.5/grasp"):
        evaluate(_claim("t4.5/grasp", test="mcnemar"), a + 0.5, b)


def test_seeds_are_pooled_and_one_seed_is_compare() -> None:
    arms = [_arms(0.05, seed) for seed in range(3)]
    a_seeds, b_seeds = [a for a, _ in arms], [b for _, b in arms]
    row = evaluate(_claim(), a_seeds, b_seeds)
    assert row.finding == compare_seeds(a_seeds, b_seeds, 1) and row.test == SEED_BOOTSTRAP
    assert row.finding.seeds == 3 and row.finding.n == 3 * N and row.verdict == "reproduced"
    assert row.mean_a == pytest.approx(np.mean([a.mean() for a in a_seeds]))
    assert evaluate(_claim(), np.stack(a_seeds), np.stack(b_seeds)).finding == row.finding  # [S, n]
    one = evaluate(_claim(), a_seeds[:1], b_seeds[:1])
    assert one.finding == compare(a_seeds[0], b_seeds[0], 1) and one.test == "permutation"
    tensors = evaluate(_claim(), torch.tensor(a_seeds[0]), torch.tensor(b_seeds[0]))
    assert tensors.finding == one.finding and tensors.mean_a == pytest.approx(a_seeds[0].mean())


def test_missing_arm_keeps_the_row_and_says_why() -> None:
    a, _ = _arms(0.05)
    row = evaluate(_claim(), a, None)
    assert row.verdict == "missing" and row.finding is None and row.reason == "'teacher' not run"
    d = row.to_dict()
    assert d["verdict"] == "missing" and d["effect"] is None and d["n"] is None and d["claim"]
    row = evaluate(_claim(), None, None, reason="ablation not in preset smoke")
    assert row.reason == "ablation not in preset smoke"
    assert missing(_claim(), "no BC run").to_dict()["reason"] == "no BC run"
    with pytest.raises(ValueError, match="reason"):
        missing(_claim(), " ")


def test_baseline_margin_is_a_baseline_row() -> None:
    a, b = _arms(0.05)
    row = baseline_margin("baseline/majority", "CLIP-RT", "majority action", "top-1 step accuracy", a, b)
    assert row.claim.kind == "baseline" and row.claim.arm_b == "majority action"
    assert "CLIP-RT beats the majority action baseline" in row.claim.text
    assert row.verdict == "reproduced" and row.finding == compare(a, b, 1)
    fewer = baseline_margin("baseline/random-q", "PROGrasp", "random", "questions", b, a, direction=-1)
    assert fewer.verdict == "reproduced" and "lower is better" in fewer.claim.text


def test_bad_input_raises_naming_the_claim() -> None:
    a, b = _arms(0.05)
    with pytest.raises(ValueError, match=r"claim 't3.2/ndcg'.*'student-1'.*same number of units"):
        evaluate(_claim(), a, b[:-1])
    with pytest.raises(ValueError, match=r"claim 't3.2/ndcg'.*b_per_seed\[1\]"):
        evaluate(_claim(), [a, a], [b, b[:-3]])
    with pytest.raises(ValueError, match=r"claim 't3.2/ndcg'.*one array per seed"):
        evaluate(_claim(), [a, a], b)
    with pytest.raises(ValueError, match=r"claim 't3.2/ndcg'.*finite"):
        evaluate(_claim(), np.r_[a[:-1], np.nan], b)
    with pytest.raises(ValueError, match="claim id"):
        _claim("finding/../x")
    with pytest.raises(ValueError, match="direction"):
        _claim(direction=0)
    with pytest.raises(ValueError, match="test"):
        _claim(test="t-test")
    report = FindingsReport("gst", [evaluate(_claim(), a, b)])
    with pytest.raises(ValueError, match="already there"):
        report.evaluate(_claim(), a, b)
    assert len(report.rows) == 1


# ------------------------------------------------------------------------------- files and MLflow


def test_files_hold_every_row(ela_home: Path) -> None:
    report = _report()
    store = RunStore("findings-run")
    json_path, md_path = report.write(store)
    assert json_path == store.path(JSON_NAME) and md_path == store.path(MD_NAME)
    data = json.loads(Path(json_path).read_text())
    assert data == report.to_dict()
    assert data["job"] == "gst" and data["confidence"] == 0.95
    assert data["counts"] == {"reproduced": 2, "contradicted": 1, "inconclusive": 1, "missing": 1}
    verdicts = {r["id"]: r["verdict"] for r in data["rows"]}
    assert verdicts == {"t3.2/ndcg": "reproduced", "t3.2/mrr": "contradicted", "ablation/ppl": "missing",
                        "fig3.3/fgsm": "inconclusive", "baseline/answer-prior": "reproduced"}  # fmt: skip
    assert data["rows"][2]["reason"] == "not in preset smoke"

    md = Path(md_path).read_text()
    assert md.startswith("# Findings: gst\n")
    claims, baselines = md.split("## Claims of the chapter")[1].split("## Reference baselines")
    assert "| `t3.2/ndcg` | the student beats the teacher on NDCG | Table 3.2: NDCG 56.9 vs 55.4 |" in claims
    ndcg = next(line for line in claims.splitlines() if "`t3.2/ndcg`" in line)
    f = report.rows[0].finding
    assert (
        f"{f.effect:+.4f} [{f.low:+.4f}, {f.high:+.4f}]" in ndcg
    )  # 2 digits of the half-width and ndcg.endswith("| **reproduced** |")
    assert "**missing: not in preset smoke**" in claims and "baseline/answer-prior" not in claims
    assert "`baseline/answer-prior`" in baselines and "teacher beats the answer prior baseline" in baselines

    plain = ela_home / "elsewhere"
    report.write(plain)  # a plain run directory works too
    assert json.loads((plain / JSON_NAME).read_text()) == data


def test_logged_to_mlflow(ela_home: Path, tmp_path: Path) -> None:
    report = _report()
    tracker = Tracker("findings-test", run_name="gst-smoke")
    report.log(tracker)
    tracker.end()

    client = MlflowClient(tracking_uri=tracking_uri())
    assert {a.path for a in client.list_artifacts(tracker.run_id, "report")} == {JSON_NAME, MD_NAME}
    got = Path(client.download_artifacts(tracker.run_id, JSON_NAME, str(tmp_path)))
    assert json.loads(got.read_text()) == report.to_dict()
    got = Path(client.download_artifacts(tracker.run_id, MD_NAME, str(tmp_path)))
    assert got.read_text() == report.markdown()

    metrics = client.get_run(tracker.run_id).data.metrics
    f = report.rows[0].finding
    assert metrics["finding/t3.2/ndcg/effect"] == f.effect
    assert (metrics["finding/t3.2/ndcg/low"], metrics["finding/t3.2/ndcg/high"]) == (f.low, f.high)
    assert metrics["finding/t3.2/ndcg/p"] == f.p_value
    codes = {k: v for k, v in metrics.items() if k.endswith("/verdict")}
    assert codes == {
        "finding/t3.2/ndcg/verdict": 1.0,
        "finding/t3.2/mrr/verdict": -1.0,
        "finding/fig3.3/fgsm/verdict": 0.0,
        "finding/baseline/answer-prior/verdict": 1.0,
    }
    assert not any(k.startswith("finding/ablation/ppl/") for k in metrics)  # missing: no numbers
    assert metrics["findings/missing"] == 1.0 and metrics["findings/reproduced"] == 2.0


def test_text_table_for_the_log(ela_home: Path) -> None:
    report = _report()
    text = report.save(RunStore("text-run"), Tracker("findings-text"))
    assert text == report.text() and "\x1b[" not in text
    assert text.splitlines()[0].strip().startswith("findings: gst")
    for row in report.rows:
        assert row.claim.id in text
    assert "contradicted" in text and "inconclusive" in text and "missing: not in" in text
    assert max(len(line) for line in text.splitlines()) <= 140
