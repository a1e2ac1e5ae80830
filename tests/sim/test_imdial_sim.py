"""IM-Dial-sim generation on real MuJoCo scenes: split properties (§4.4.1), region labels (eq. 4.2),
truthful dialogs, the IM-Dial round trip, PNG images and determinism by seed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from ela.platform.imdial import SPLITS, read_split, write_split
from ela.sim.prograsp.imdial_sim import generate_imdial_sim, read_scenes, scene_spec_from_json
from ela.sim.prograsp.intentions import load_intentions
from ela.sim.prograsp.sim_user import SimUser, answer_kind
from ela.sim.world.scene import build_scene

SIZES = {"train": 10, "val": 4, "test-seen": 6, "test-unseen": 6, "test-cluttered": 6}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> dict[str, tuple[list, dict]]:
    """{split: (records, scene metadata by id)} of a graphs-only generation."""
    out = tmp_path_factory.mktemp("imdial")
    paths = generate_imdial_sim(out, sizes=SIZES, seed=3, image_size=96, render_images=False)
    assert set(paths) == set(SPLITS)
    data = {}
    for split, path in paths.items():
        name, records = read_split(path)
        assert name == split and len(records) == SIZES[split]
        data[split] = (records, read_scenes(path))
    return data


def _categories(meta: dict, ids: list[int]) -> set[str]:
    return {meta["graph"]["objects"][i]["category"] for i in ids}


def test_unseen_categories_only_in_test_unseen(dataset):
    held_out = load_intentions().held_out
    for split in ("train", "val", "test-seen", "test-cluttered"):
        for meta in dataset[split][1].values():
            assert not {o["category"] for o in meta["graph"]["objects"]} & held_out, (split, meta["id"])
    for meta in dataset["test-unseen"][1].values():
        assert _categories(meta, [meta["target_id"]]) <= held_out


def test_candidates_are_the_objects_that_satisfy_the_instruction(dataset):
    table = load_intentions()
    for split, (records, metas) in dataset.items():
        for rec in records:
            meta = metas[rec.id]
            intention = table.get(meta["intention"])
            assert rec.instruction == meta["instruction"] and rec.instruction in intention.phrasings
            objects = meta["graph"]["objects"]
            satisfy = [o["id"] for o in objects if intention.satisfied_by(o["category"])]
            assert sorted(meta["candidate_ids"]) == satisfy and len(satisfy) >= 2, (split, rec.id)
            assert len(objects) > len(satisfy)  # there are distractors
            assert rec.candidates == [tuple(float(v) for v in objects[i]["box"]) for i in satisfy]
            assert rec.target in rec.candidates
            assert rec.target == tuple(float(v) for v in objects[meta["target_id"]]["box"])
            assert rec.region_labels[0] == rec.candidates


def test_test_splits_have_no_rounds_and_dialog_splits_do(dataset):
    for split in ("test-seen", "test-unseen", "test-cluttered"):
        assert all(not r.rounds and len(r.region_labels) == 1 for r in dataset[split][0])
    for split in ("train", "val"):
        assert all(1 <= len(r.rounds) <= 3 for r in dataset[split][0])


def test_region_labels_shrink_to_the_target_as_answers_rule_candidates_out(dataset):
    ended_on_target = 0
    for split in ("train", "val"):
        records, metas = dataset[split]
        for rec in records:
            meta = metas[rec.id]
            user = SimUser(meta["target_id"], meta["graph"], 0)
            assert len(rec.region_labels) == len(rec.rounds) + 1
            for n, rnd in enumerate(rec.rounds, start=1):
                before, after = rec.region_labels[n - 1], rec.region_labels[n]
                assert rec.target in after and set(after) <= set(before)
                assert rnd.region in before  # the questioner asks about a remaining candidate
                kind = answer_kind(rnd.answer)
                assert kind == {True: "yes", False: "no", None: "which"}[user.is_about_target(rnd.question)]
                if kind == "yes":
                    assert rnd.region == rec.target and after == [rec.target]
                if kind == "no" and after != [rec.target]:
                    assert set(after) == set(before) - {rnd.region}
            ended_on_target += rec.region_labels[-1] == [rec.target]
    assert ended_on_target >= 10  # most dialogs pin the target within T = 3 rounds


def test_cluttered_packs_more_objects_and_hides_more_of_them(dataset):
    def stats(split):
        metas = dataset[split][1].values()
        objects = [o for m in metas for o in m["graph"]["objects"]]
        return len(objects) / len(metas), sum(o["visible"] for o in objects) / len(objects)

    seen_n, seen_vis = stats("test-seen")
    clut_n, clut_vis = stats("test-cluttered")
    assert clut_n > seen_n + 2
    assert clut_vis < seen_vis


def test_records_round_trip_through_the_imdial_format(dataset, tmp_path):
    for split, (records, _) in dataset.items():
        path = write_split(tmp_path / f"{split}.json", split, records)
        again = read_split(path)[1]
        assert [r.to_json() for r in again] == [r.to_json() for r in records]


def test_scene_spec_rebuilds_the_same_scene(dataset):
    meta = next(iter(dataset["test-seen"][1].values()))
    scene = build_scene(scene_spec_from_json(meta["spec"]), with_arm=False, image_size=96)
    try:
        graph = scene.graph()
    finally:
        scene.close()
    assert [o["box"] for o in graph["objects"]] == [o["box"] for o in meta["graph"]["objects"]]


def test_same_seed_same_files_and_images_next_to_the_split(tmp_path):
    sizes = {"train": 2, "test-unseen": 1}
    a = generate_imdial_sim(tmp_path / "a", sizes=sizes, seed=5, image_size=64)
    b = generate_imdial_sim(tmp_path / "b", sizes=sizes, seed=5, image_size=64)
    c = generate_imdial_sim(tmp_path / "c", sizes=sizes, seed=6, image_size=64, render_images=False)
    for split in sizes:
        assert a[split].read_bytes() == b[split].read_bytes()
        scenes = Path(str(a[split]).replace(".json", ".scenes.jsonl"))
        assert scenes.read_bytes() == Path(str(b[split]).replace(".json", ".scenes.jsonl")).read_bytes()
        assert a[split].read_bytes() != c[split].read_bytes()
        for rec in read_split(a[split])[1]:
            assert not Path(rec.image).is_absolute()
            png = a[split].parent / rec.image
            with Image.open(png) as img:
                assert img.size == (64, 64) and img.mode == "RGB"
            assert png.read_bytes() == (b[split].parent / rec.image).read_bytes()
        assert not list((tmp_path / "c").rglob("*.png"))
    assert json.loads(a["train"].read_text())["split"] == "train"


def test_unknown_split_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="'test'"):
        generate_imdial_sim(tmp_path, sizes={"test": 1})
