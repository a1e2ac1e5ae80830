"""GST's silver generation fleet on a real local Ray: a killed generator actor changes no silver dialog.

Issue 5, §4: a killed actor is replaced and its unfinished shards are done again exactly once (the
store's manifest), so the silver data is the same as without the fault.
"""

import pytest
import ray
from toy_dialogs import toy_world

from ela.models.decoding import SamplingConfig
from ela.models.text import WordTokenizer
from ela.platform.store import RunStore
from ela.workers.fleet import run_fleet
from ela.workers.gst.actors import GenerationActor
from ela.workers.gst.learner import DialogLearner, DialogTrainConfig

COLORS = ["red", "green", "blue", "yellow"]
STAGE, ROUNDS, SEED = "silver/iter1", 3, 7919
SHARDS, SHARD_SIZE = 6, 4


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> tuple[str, str, dict]:
    """Tiny trained questioner and teacher checkpoints, and the regions of gold + unlabeled images."""
    out = tmp_path_factory.mktemp("gst-fleet")
    regions, dialogs = toy_world(16 + SHARDS * SHARD_SIZE, seed=0, colors=COLORS)
    gold = dialogs[:16]
    texts = [d["caption"] for d in gold] + [t for d in gold for r in d["rounds"] for t in r.values()]
    tok = WordTokenizer.build(texts)
    cfg = DialogTrainConfig(
        d_model=32, n_heads=2, enc_layers=1, dec_layers=1, epochs=40, batch_size=16, lr=3e-3
    )
    learner = DialogLearner(cfg, tok)
    learner.train("questioner", gold, regions, str(out / "questioner.pt"))
    learner.train("teacher", gold, regions, str(out / "teacher.pt"))
    return str(out / "questioner.pt"), str(out / "teacher.pt"), regions


def _generate(store: RunStore, checkpoints, kill_after_first: bool = False):
    """Silver generation of the unlabeled images as GSTJob.iteration runs it, with 2 actors. With
    ``kill_after_first``, the second actor's process is killed as soon as the first shard finishes
    (it then still has a shard in flight). Returns the fleet's report and the shards done at the kill."""
    questioner, teacher, regions = checkpoints
    images = [{"image_id": i, "caption": "a table with things"} for i in range(16, 16 + SHARDS * SHARD_SIZE)]
    shards = [images[i : i + SHARD_SIZE] for i in range(0, len(images), SHARD_SIZE)]
    regions_ref = ray.put(regions)  # one object-store copy, as GSTJob.regions
    sampling = SamplingConfig(max_len=12)
    first_actors, done_at_kill = {}, []

    def make(slot):
        actor = GenerationActor.remote(store, questioner, teacher, sampling, regions_ref)
        first_actors.setdefault(slot, actor)
        return actor

    def on_result(index, result, finished, total):
        if kill_after_first and finished == 1:
            done_at_kill.extend(store.done_indices(STAGE))
            ray.kill(first_actors[1], no_restart=True)  # the actor process dies, mid-shard

    report = run_fleet(make, "generate_shard", list(range(len(shards))), n_actors=2,
                       is_done=lambda k: store.is_done(STAGE, k),
                       args=lambda k: (STAGE, k, shards[k], ROUNDS, SEED), on_result=on_result)  # fmt: skip
    return report, done_at_kill


@pytest.mark.slow  # a fleet with an actor killed mid-run
def test_a_killed_generator_actor_leaves_the_silver_data_unchanged(ray_local, tmp_path, checkpoints):
    clean = RunStore("gst-clean", home=str(tmp_path))
    report, _ = _generate(clean, checkpoints)
    assert report.restarts == 0 and sorted(report.results) == list(range(SHARDS))
    assert [r["dialogs"] for _, r in sorted(report.results.items())] == [SHARD_SIZE] * SHARDS

    faulty = RunStore("gst-faulty", home=str(tmp_path))
    report, done_at_kill = _generate(faulty, checkpoints, kill_after_first=True)
    assert report.restarts >= 1
    assert len(done_at_kill) < SHARDS  # the kill came while shards were still unfinished
    assert sorted(report.results) == list(range(SHARDS))

    # the same manifest: the same shards, byte for byte
    clean_manifest, faulty_manifest = clean.manifest(STAGE), faulty.manifest(STAGE)
    assert [m["index"] for m in clean_manifest] == list(range(SHARDS))
    assert [m["index"] for m in faulty_manifest] == [m["index"] for m in clean_manifest]
    assert [m["sha256"] for m in faulty_manifest] == [m["sha256"] for m in clean_manifest]
    for index in range(SHARDS):
        silver = faulty.read_jsonl(STAGE, index)
        assert silver == clean.read_jsonl(STAGE, index)
        assert [len(d["rounds"]) for d in silver] == [ROUNDS] * SHARD_SIZE
    # no duplicates: every unlabeled image has exactly one silver dialog
    ids = [d["image_id"] for d in faulty.iter_jsonl(STAGE)]
    assert sorted(ids) == list(range(16, 16 + SHARDS * SHARD_SIZE))
    # the teacher answers in the gold style, so these are real dialogs, not noise
    answers = [r["answer"] for d in faulty.iter_jsonl(STAGE) for r in d["rounds"]]
    assert sum(a.startswith("it is") for a in answers) >= 3 * len(answers) // 4
