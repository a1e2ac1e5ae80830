"""The GST sweep (``sweep.*``, orchestration/gst/sweep.py): Table 3.2's ablations and Table 3.3's
low-data regime run as arms of one job, whose findings report fills their rows."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from ela.orchestration.gst.config import parse
from ela.platform.config import ConfigError
from ela.platform.visdial import read_dialogs

SMOKE = ["preset=smoke", "telemetry=false", "robustness=false"]


def _read(run: Path, name: str):
    return json.loads((run / name).read_text())


def _ndcg(units: dict) -> dict:
    return {(i, t): v for i, t, v in zip(units["image_id"], units["round"], units["ndcg"], strict=True)}


@pytest.mark.slow
def test_one_job_runs_every_arm_and_its_findings_fill_the_ablation_and_low_data_rows(ela_home, ray_local):
    from ela.orchestration import gst_iter

    assert gst_iter.main([*SMOKE, "sweep.arms=[no-ppl,no-mcr,no-iir]", "sweep.gold_fraction=0.5"]) == 0
    (run,) = [p for p in (ela_home / "runs").iterdir() if (p / "state.json").exists()]
    state, rows = _read(run, "state.json"), {r["id"]: r for r in _read(run, "report/findings.json")["rows"]}

    # each ablation row pairs iteration 1's student with the arm's on the same val rounds
    main = _ndcg(_read(run, "eval/student-iter1.json")["val"])
    for key in ("no-ppl", "no-mcr", "no-iir"):
        arm = _ndcg(_read(run, f"eval/ablation/{key}/student-iter1.json")["val"])
        row = rows[f"t3.2/{key}"]
        assert row["verdict"] != "missing" and row["n"] == len(main) == len(arm) == 80
        assert row["effect"] == pytest.approx(np.mean([main[k] - arm[k] for k in main]))
    # without PPL every answer of iteration 1's own silver is kept; without MCR the same ones as iteration
    # 1 (neither generates silver of its own); without IIR its own random images and their silver
    assert state["ablation/no-ppl/iter1/filter"]["kept"] == state["iter1/filter"]["total"] > 0
    assert state["ablation/no-mcr/iter1/filter"]["kept"] == state["iter1/filter"]["kept"]
    assert not {"ablation/no-ppl/iter1/generate", "ablation/no-mcr/iter1/generate"} & set(state)
    drawn, retrieved = _read(run, "ablation/no-iir/iir.json"), _read(run, "iir.json")
    assert len(drawn) == len(retrieved) and drawn != retrieved and "ablation/no-iir/iter1/generate" in state
    assert state["ablation/no-iir/iir"]["in_domain_precision"] < state["iir"]["in_domain_precision"]

    # the low-data arm: the first half of the job's gold dialogs, its own teacher, questioner and student
    gold, low = read_dialogs(run / "gold/train.json"), read_dialogs(run / "gold/regime/train.json")
    assert [d.image_id for d in low] == [d.image_id for d in gold[: len(gold) // 2]] and len(low) == 12
    assert {"regime/teacher", "regime/questioner", "regime/iter1/student"} <= set(state)
    gain = {
        f: {k: s[k] - t[k] for k in s}
        for f, s, t in [
            (0.5, _ndcg(_read(run, "eval/regime/student-iter1.json")["val"]),
             _ndcg(_read(run, "eval/regime/teacher.json")["val"])),
            (1.0, main, _ndcg(_read(run, "eval/teacher.json")["val"])),
        ]
    }  # fmt: skip
    row = rows["t3.3/low-data"]
    assert (row["arm_a"], row["arm_b"]) == ("gain, 50% gold", "gain, 100% gold")
    assert row["effect"] == pytest.approx(np.mean([gain[0.5][k] - gain[1.0][k] for k in gain[1.0]]))

    # a resumed finished job runs nothing again and writes the same findings
    before = _read(run, "report/findings.json")
    assert gst_iter.main([*SMOKE, "sweep.arms=[no-ppl,no-mcr,no-iir]", "sweep.gold_fraction=0.5",
                          f"resume={run.name}"]) == 0  # fmt: skip
    assert _read(run, "report/findings.json") == before and _read(run, "state.json") == state


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (["sweep.arms=[no-ppl,no-xyz]"], "sweep.arms=['no-ppl', 'no-xyz']: no arm no-xyz; expected distinct"),
        (["sweep.arms=[no-ppl,no-ppl]"], "sweep.arms=['no-ppl', 'no-ppl']: no-ppl given twice; expected"),
        (["gold_fraction=0.3", "sweep.gold_fraction=0.3"], "sweep.gold_fraction=0.3: expected less than"),
        (["ppl=false", "sweep.arms=[no-ppl,no-mcr]"], "sweep.arms=['no-ppl', 'no-mcr']: the job itself runs"),
        (
            ["dialog.mcr=false", "sweep.arms=[no-mcr]"],
            "sweep.arms=['no-mcr']: the job itself runs no-mcr (dial",
        ),
        (["sweep.arms=[no-mcr]", "findings.no_mcr=abc"], "findings.no_mcr and sweep.arms=no-mcr: each names"),
        (
            ["sweep.gold_fraction=0.1", "findings.regime=abc"],
            "findings.regime and sweep.gold_fraction=0.1: each",
        ),
    ],
)
def test_a_sweep_the_job_cannot_run_is_refused_naming_the_key(overrides, expected):
    with pytest.raises(ConfigError, match="^" + re.escape(expected)):
        parse(["preset=smoke", *overrides])
