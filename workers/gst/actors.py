"""Ray wrappers of GST's roles: the generator fleet's worker, and remote training and evaluation."""

from __future__ import annotations

import time

import ray
import torch

from ela.models.decoding import SamplingConfig
from ela.models.text import WordTokenizer
from ela.platform.progress import EpochProgress
from ela.platform.store import RunStore
from ela.workers.gst.learner import DialogLearner, DialogTrainConfig
from ela.workers.gst.roles import Questioner, Teacher, VisDialEvaluator, generate_dialogs


class GenerationWorker:
    """Holds a questioner and a teacher and turns a shard of unlabeled images into silver dialogs."""

    def __init__(
        self,
        store: RunStore,
        questioner: str,
        teacher: str,
        sampling: SamplingConfig,
        regions: dict,
        reask: int = 0,
    ):
        """``reask`` > 0: a question none of SimDial's forms parses is asked again up to that many times."""
        torch.set_num_threads(1)
        self.store, self.regions = store, regions
        self.questioner = simdial_questioner(questioner, sampling, reask)
        self.teacher = Teacher(teacher, SamplingConfig(**{**sampling.__dict__, "block_ngram": 0}))

    def generate_shard(self, stage: str, index: int, images: list[dict], rounds: int, seed: int) -> dict:
        """Write ``stage`` shard ``index``; a shard already done is left as it is (exactly once)."""
        if self.store.is_done(stage, index):
            return {"dialogs": 0, "seconds": 0.0}
        start = time.perf_counter()
        # the seed depends on the shard alone, so a redone shard is the same silver data
        before = dict(self.questioner.stats)
        dialogs = generate_dialogs(self.questioner, self.teacher, images, self.regions, rounds, seed + index)
        self.store.write_jsonl(stage, index, dialogs)
        asked = {k: v - before[k] for k, v in self.questioner.stats.items()}
        return {"dialogs": len(dialogs), "seconds": time.perf_counter() - start, **asked}


def simdial_questioner(checkpoint: str, sampling: SamplingConfig, reask: int = 0) -> Questioner:
    """A questioner that re-asks, up to ``reask`` times, questions that are none of SimDial's forms."""
    from ela.sim.gst.question_forms import question_kind
    from ela.sim.world.objects import CATEGORIES

    if reask == 0:  # real VisDial, or re-asking off: no form test, no malformed count
        return Questioner(checkpoint, sampling)
    categories = tuple(sorted(CATEGORIES))
    return Questioner(checkpoint, sampling, lambda q: question_kind(q, categories) is not None, reask)


GenerationActor = ray.remote(num_cpus=1, max_restarts=0)(GenerationWorker)


@ray.remote(num_cpus=1)
def train_dialog_model(
    cfg: DialogTrainConfig,
    vocab: list[str],
    role: str,
    gold: list[dict],
    regions: dict,
    out_path: str,
    store: RunStore | None = None,
    silver_stages: list[str] = (),
    init: str = "",
    hub: str | None = None,
    name: str = "",
) -> dict:
    """Train ``role`` on gold + the silver dialogs of ``silver_stages`` (read from the store here, so the
    driver never ships them), from the weights of checkpoint ``init`` if given; returns the learner's
    metrics. Each epoch is a line of this worker's log and, with the driver's bus ``hub``, a message on
    ``ela/<run_id>/learner/<name>/progress``, which the driver prints in the job log."""
    silver = [d for stage in silver_stages for d in store.iter_jsonl(stage)] if silver_stages else []
    learner = DialogLearner(cfg, WordTokenizer(vocab))
    name = name or role
    run_id = store.run_id if store is not None else ""
    progress = EpochProgress(f"train {name}", cfg.epochs, hub, run_id, "learner", name.replace("/", "-"))
    try:
        return learner.train(role, gold, regions, out_path, silver=silver, init=init, progress=progress)
    finally:
        progress.close()


@ray.remote(num_cpus=1)
def evaluate_checkpoint(checkpoint: str, dialogs: list[dict], regions: dict, dense: dict) -> dict:
    torch.set_num_threads(1)
    return VisDialEvaluator(checkpoint).evaluate(dialogs, regions, dense)


@ray.remote(num_cpus=1)
def train_mlm_state(corpus: list[str], vocab: list[str], steps: int, seed: int) -> dict:
    """The dialog MLM of the random token attack (models/gst/mlm.py), trained here on one core while
    the robustness tasks run the attacks that need no MLM; returns its state dict."""
    from ela.models.gst.mlm import train_mlm

    torch.set_num_threads(1)
    return train_mlm(corpus, WordTokenizer(vocab), steps=steps, seed=seed).state_dict()


@ray.remote(num_cpus=1)
def robustness_of(checkpoint: str, dialogs: list[dict], dense: dict, regions: dict, mlm_ref: list,
                  vocab: list[str], epsilons: list[float], rates: list[float],
                  seeds: int) -> dict:  # fmt: skip
    """Every §3.6 attack's NDCG for one checkpoint (see workers/gst/robustness.py). ``mlm_ref`` is
    ``[ref]``, the reference of :func:`train_mlm_state`'s result inside a list so that Ray does not wait
    for it before the task starts: it is fetched only for the token attack, after the others."""
    from ela.models.gst.mlm import DialogMLM
    from ela.workers.gst.robustness import RobustnessEvaluator, load_synonyms, robustness_report

    torch.set_num_threads(1)

    def mlm() -> DialogMLM:
        model = DialogMLM(len(vocab))
        model.load_state_dict(ray.get(mlm_ref[0]))
        return model.eval()

    evaluator = RobustnessEvaluator(checkpoint, dialogs, dense, regions)
    return robustness_report(evaluator, mlm, load_synonyms(), epsilons, rates, seeds)
