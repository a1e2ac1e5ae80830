"""The online episode (workers/prograsp/online.py) on real IM-Dial-sim scenes, with stand-in modules.

The stand-ins below are test fixtures, not the method: VG proposes the scene's plausible objects
(the candidates of the instruction) with equal probability, Q-gen asks about a box by a description
from the scene graph, A-int reads yes / no / a named object from the answer. None of them is told the
target; only the simulated user knows it.
"""

from __future__ import annotations

import math
import random
import warnings
from pathlib import Path

import numpy as np
import pytest

# Imported before anything renders: open_clip pulls in triton, whose LLVM crashes the process when
# Mesa's llvmpipe (EGL rendering) has loaded its own LLVM first.
from ela.models.clip.model import ClipConfig, create_clip, save_checkpoint
from ela.models.prograsp.pragmatic import GroundingFns
from ela.platform.store import RunStore
from ela.sim.prograsp.imdial_sim import generate_imdial_sim, read_scenes
from ela.sim.prograsp.sim_user import answer_kind, describe, label, parse_mention, resolve
from ela.workers.prograsp.evaluator import EvalConfig
from ela.workers.prograsp.features import ProposalConfig, encode_split
from ela.workers.prograsp.online import (
    OnlineConfig,
    box_iou,
    build_episode_scene,
    choose_box,
    load_module_factory,
    non_ambiguous_entry,
    run_online_episode,
    summarize,
)
from ela.workers.prograsp.online_actors import STAGE, PrograspOnlineEvaluator
from ela.workers.prograsp.train import ModuleTrainConfig, train_module

N_RECORDS = 5


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("imdial")
    paths = generate_imdial_sim(out, {"test-seen": N_RECORDS}, seed=7, render_images=False)
    return list(read_scenes(paths["test-seen"]).values())


def stand_in_modules(meta: dict, seed: int = 0):
    """(vg, qgen, aint) over the scene graph's boxes, knowing the candidates but not the target."""
    graph = meta["graph"]
    by_box = {tuple(float(v) for v in o["box"]): o for o in graph["objects"] if o["box"]}
    candidates = [tuple(float(v) for v in graph["objects"][i]["box"]) for i in meta["candidate_ids"]]
    asked: dict[str, tuple] = {}
    rng = random.Random(seed)

    def propose(dialog):
        return list(candidates)

    def log_prob(dialog, regions):
        return np.full(len(regions), -math.log(len(regions)))

    def qgen(history, box):
        obj = by_box[tuple(box)]
        question = f"Do you want the {describe(obj, graph, rng) or label(obj['category'])}?"
        asked[question] = tuple(box)
        return question

    def aint(question, answer, regions):
        box, kind = asked[question], answer_kind(answer)
        named = {tuple(float(v) for v in o["box"]) for o in resolve(parse_mention(answer), graph) if o["box"]}
        if kind == "yes":
            good = {box}
        elif kind == "no" and named - {box}:
            good = named - {box}
        elif kind == "no":
            good = {tuple(r) for r in regions} - {box}
        else:
            good = {tuple(r) for r in regions}
        return np.array([0.0 if tuple(r) in good else math.log(1e-3) for r in regions])

    return GroundingFns(propose, log_prob), qgen, aint


def test_box_iou():
    assert box_iou([0, 0, 10, 10], [0, 0, 10, 10]) == 1.0
    assert box_iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(50 / 150)
    assert box_iou([0, 0, 1, 1], [2, 2, 3, 3]) == 0.0


def test_prograsp_discovers_targets_that_silent_grasp_guesses(scenes):
    rows = {m: [] for m in ("silent", "literal", "prograsp")}
    for k, meta in enumerate(scenes):
        for method in rows:
            vg, qgen, aint = stand_in_modules(meta, seed=k)
            rows[method].append(run_online_episode(meta, method, vg, qgen, aint, T=3, lam=0.9, rng=k))
    for method, episodes in rows.items():
        for r in episodes:
            assert r["ambiguous"] and r["n_candidates"] >= 2  # IM-Dial-sim has >= 2 candidates
            assert r["discovered"] == (box_iou(r["chosen_box"], r["target_box"]) > 0.5)
            if r["grasp_success"]:  # a success lifts the target, which only the right box gives
                assert r["discovered"] and r["lifted_object_id"] == r["target_id"]
            if not r["discovered"]:
                assert not r["grasp_success"] and r["lifted_object_id"] != r["target_id"]
        assert all(r["questions"] == (0 if method == "silent" else 3) for r in episodes)
    table = {m: summarize(e) for m, e in rows.items()}
    print({m: (t["discovery"], t["grasp_success"]) for m, t in table.items()})
    # the stand-in VG ignores answers: LiteralGrasp (λ = 0) chooses as SilentGrasp does
    assert [r["chosen_box"] for r in rows["literal"]] == [r["chosen_box"] for r in rows["silent"]]
    # PROGrasp reads the truthful answers (line 7 reads the last one only: a last "no" among 3 can miss)
    assert table["prograsp"]["discovery"] >= 0.8
    assert table["prograsp"]["discovery"] > table["silent"]["discovery"]
    assert table["prograsp"]["grasp_success"] >= table["silent"]["grasp_success"]
    assert table["prograsp"]["grasp_success"] > 0.0


def test_the_random_proposal_baseline_grasps_a_seeded_object_box(scenes):
    meta = scenes[0]
    boxes = [tuple(float(v) for v in o["box"]) for o in meta["graph"]["objects"] if o["box"]]
    vg, qgen, aint = stand_in_modules(meta)
    picks = [choose_box("random", "", vg, qgen, aint, str, 3, 0.9, np.random.default_rng(s), boxes)[0]
             for s in range(20)]  # fmt: skip
    assert set(picks) <= set(boxes) and len(set(picks)) > 1  # any object of the scene, not only candidates
    again = choose_box("random", "", vg, qgen, aint, str, 3, 0.9, np.random.default_rng(3), boxes)
    assert again == (picks[3], [""], 0)  # seeded, and it asks nothing
    r = run_online_episode(meta, "random", vg, qgen, aint, rng=3, answer_fn=str)  # from the scene's boxes
    assert tuple(r["chosen_box"]) == picks[3] and r["questions"] == 0 and r["dialog"] == [meta["instruction"]]
    with pytest.raises(ValueError, match="method 'random': expected the scene's proposals"):
        choose_box("random", "", vg, qgen, aint, str, 3, 0.9, np.random.default_rng(0))


def test_answer_fn_replaces_the_simulated_user(scenes):
    meta = scenes[0]
    vg, qgen, aint = stand_in_modules(meta)
    heard: list[str] = []

    def person(question: str) -> str:
        heard.append(question)
        return "no"

    r = run_online_episode(meta, "prograsp", vg, qgen, aint, T=2, lam=0.9, rng=0, answer_fn=person)
    assert len(heard) == 2 and r["dialog"][1::2] == heard and r["dialog"][2::2] == ["no", "no"]


def test_errors_name_what_is_wrong(scenes, tmp_path):
    vg, qgen, aint = stand_in_modules(scenes[0])
    with pytest.raises(ValueError, match="method"):
        run_online_episode(scenes[0], "telepathy", vg, qgen, aint)
    with pytest.raises(ValueError, match="--modules"):
        load_module_factory("no-colon-here")
    (tmp_path / "mods.py").write_text("x = 1\n")
    with pytest.raises(ValueError, match="no callable 'make'"):
        load_module_factory(f"{tmp_path / 'mods.py'}:make")


STAND_IN_FACTORY = '''
import math
import numpy as np
# Imported before anything renders: open_clip pulls in triton, whose LLVM crashes the process when
# Mesa's llvmpipe (EGL rendering) has loaded its own LLVM first.
from ela.models.clip.model import ClipConfig, create_clip, save_checkpoint
from ela.models.prograsp.pragmatic import GroundingFns

def make(image, boxes):
    """Test stand-in: VG proposes every box equally, Q-gen asks by box, A-int reads yes / no."""
    assert image.ndim == 3 and image.shape[2] == 3
    boxes, asked = [tuple(b) for b in boxes], {}

    def qgen(history, box):
        question = f"Is it the object at {[round(v) for v in box]}?"
        asked[question] = tuple(box)
        return question

    def aint(question, answer, regions):
        yes = answer.lower().startswith("y")
        return np.array([0.0 if (tuple(r) == asked[question]) == yes else -5.0 for r in regions])

    uniform = lambda dialog, regions: np.full(len(regions), -math.log(len(regions)))
    return GroundingFns(lambda dialog: boxes, uniform), qgen, aint
'''


def test_ela_grasp_reads_answers_from_stdin(tmp_path, ela_home, monkeypatch, capsys):
    import io
    import json

    from PIL import Image

    from ela.orchestration.cli import main

    (tmp_path / "stand_in.py").write_text(STAND_IN_FACTORY)
    monkeypatch.setattr("sys.stdin", io.StringIO("no\nyes\n"))
    out = tmp_path / "episode"
    argv = ["grasp", "--instruction", "I am thirsty.", "--modules", f"{tmp_path / 'stand_in.py'}:make",
            "--T", "2", "--seed", "3", "--out", str(out)]  # fmt: skip
    rc = main(argv)
    text = capsys.readouterr().out
    assert "intention 'thirsty'" in text
    questions = [line for line in text.splitlines() if line.startswith("robot: Is it the object at")]
    assert len(questions) == 2
    report = json.loads((out / "episode.json").read_text())
    assert report["dialog"][2::2] == ["no", "yes"]  # the person's answers, in order
    # A-int on "yes" puts the last asked box first: that is the box the robot grasps
    last_asked = json.loads(questions[-1].split(" at ")[1].rstrip("?"))
    assert [round(v) for v in report["chosen_box"]] == last_asked
    assert Image.open(out / "frame.png").size == (128, 128)
    assert (out / "after.png").is_file()
    assert rc == (0 if report["success"] else 1)
    if report["success"]:
        assert report["lifted"] == report["chosen"] and f"lifted the {report['lifted']}" in text


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[dict, Path]:
    """({split: file}, checkpoint folder): a random CLIP and 1-epoch modules on 2 train records."""
    tmp = tmp_path_factory.mktemp("trained")
    paths = generate_imdial_sim(tmp / "data", {"train": 2, "test-seen": 2}, seed=1, render_images=True)
    ckpt = tmp / "checkpoints"
    cfg = ClipConfig()
    save_checkpoint(create_clip(cfg)[0], cfg, ckpt / "clip.pt")
    encode_split(paths["train"], str(ckpt / "clip.pt"), tmp / "train.pt")
    tiny = ModuleTrainConfig(vg_epochs=1, dialog_epochs=1, d_model=32, vg_hidden=32)
    for module in ("vg", "qgen", "aint"):
        train_module(module, tiny, paths["train"], str(tmp / "train.pt"), str(ckpt / "clip.pt"),
                     str(ckpt / f"{module}.pt"))  # fmt: skip
    return paths, ckpt


def test_trained_checkpoints_drive_an_episode(trained):
    """The checkpoint directory of `--modules`, its crops encoded as the modules were trained."""
    paths, ckpt = trained
    factory = load_module_factory(str(ckpt))
    meta = next(iter(read_scenes(paths["test-seen"]).values()))
    scene, arm = build_episode_scene(meta)
    rgb = scene.render()[0]
    boxes = [tuple(float(v) for v in o["box"]) for o in meta["graph"]["objects"] if o["box"]]
    with warnings.catch_warnings():  # proposal_features carries the colour descriptor VG reads
        warnings.filterwarnings("error", message="proposal features without 'colour'")
        vg, qgen, aint = factory(rgb, boxes)
        r = run_online_episode(meta, "prograsp", vg, qgen, aint, T=1, rng=0, scene=(scene, arm))
    scene.close()
    assert r["questions"] == 1 and isinstance(r["dialog"][1], str) and r["dialog"][1]
    assert tuple(r["chosen_box"]) in boxes


def test_non_ambiguous_entry_leaves_the_target_alone(scenes):
    meta = scenes[0]
    old = meta["graph"]["objects"]
    entry = non_ambiguous_entry(meta)
    new = entry["graph"]["objects"]
    target = new[entry["target_id"]]
    assert entry["candidate_ids"] == [entry["target_id"]] and entry["id"] == f"{meta['id']}-single"
    assert len(new) == len(old) - (len(meta["candidate_ids"]) - 1) and target["box"] is not None
    was = old[meta["target_id"]]
    assert (target["category"], target["color"]) == (was["category"], was["color"])
    dropped = {(old[i]["category"], old[i]["color"]) for i in meta["candidate_ids"]} - {
        (was["category"], was["color"])
    }
    assert not dropped & {(o["category"], o["color"]) for o in new}
    vg, qgen, aint = stand_in_modules(entry)  # one candidate: even SilentGrasp finds it
    r = run_online_episode(entry, "silent", vg, qgen, aint)
    assert not r["ambiguous"] and r["n_candidates"] == 1 and r["discovered"]
    assert summarize([r])["non_ambiguous"]["episodes"] == 1 and summarize([r])["ambiguous"]["episodes"] == 0


def test_online_actor_runs_every_method_on_the_same_scene_once(trained, ela_home):
    paths, ckpt = trained
    store = RunStore("online-test")
    ids = sorted(read_scenes(paths["test-seen"]))
    ev = PrograspOnlineEvaluator(store, *(str(ckpt / f"{m}.pt") for m in ("clip", "vg", "qgen", "aint")),
                                 EvalConfig(), ProposalConfig(), OnlineConfig())  # fmt: skip
    assert ev.run_scene(0, paths["test-seen"], ids[0], False, 2, 0.9)["episodes"] == 4
    assert ev.run_scene(1, paths["test-seen"], ids[1], True, 2, 0.9)["episodes"] == 4
    assert ev.run_scene(0, paths["test-seen"], ids[0], False, 2, 0.9)["episodes"] == 0  # done: skipped
    rows = list(store.iter_jsonl(STAGE))
    assert [(r["index"], r["method"]) for r in rows] == [
        (i, m) for i in (0, 1) for m in ("silent", "literal", "prograsp", "random")
    ]
    assert [r["ambiguous"] for r in rows] == [True] * 4 + [False] * 4
    assert [r["questions"] for r in rows] == [0, 2, 2, 0] * 2
    for k in (0, 4):  # the same seeds: the dialog does not depend on λ, only the choice does
        assert rows[k + 1]["dialog"] == rows[k + 2]["dialog"]
        assert rows[k]["source"] == ids[k // 4] and rows[k]["id"].startswith(ids[k // 4])
    other = PrograspOnlineEvaluator(store, *(str(ckpt / f"{m}.pt") for m in ("clip", "vg", "qgen", "aint")),
                                    EvalConfig(), ProposalConfig(), OnlineConfig(),
                                    stage="online/seed1/episodes")  # fmt: skip
    assert other.run_scene(0, paths["test-seen"], ids[0], False, 2, 0.9)["episodes"] == 4  # its own shards
    for r in rows:
        assert r["grasp_success"] <= r["discovered"]  # success lifts the target: the box found it
