"""``ela pretrain-clip``: pretrain the embedded tiny CLIP on the sim's image-caption pairs.

Render pairs (Ray tasks, cached by data config) -> a Ray ``Learner`` trains epoch by epoch with the
contrastive loss of eq. 5.2 -> evaluate on held-out scenes (recall@1/@5 among 100, zero-shot
category accuracy on crops) -> write the checkpoint to ``<ELA_HOME>/checkpoints/clip/`` keyed by the
config's hash. One MLflow run (stages ``pairs``, ``train``, ``eval``) holds the config and curves.

``ensure_pretrained_clip(cfg)`` is the door for every pipeline's embedded default: it returns the
cached checkpoint, pretraining it first when it is missing. Drivers choose it with
``clip.pretrained=ela-sim`` (``resolve_clip``; ``clip_checkpoint`` puts it into a job's run).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ela.models.checkpoint import FORMAT
from ela.models.clip.model import ClipConfig, config_hash
from ela.models.clip.train import TrainConfig
from ela.platform.config import load_config
from ela.platform.home import local_home
from ela.workers.clip.data import PairDataConfig

EMBEDDED = "ela-sim"  # the ClipConfig.pretrained value that means "the sim-pretrained checkpoint"


@dataclass
class PretrainConfig:
    clip: ClipConfig = field(default_factory=ClipConfig)  # the architecture; pretrained must be ""
    data: PairDataConfig = field(default_factory=PairDataConfig)  # rendered pairs
    train: TrainConfig = field(default_factory=lambda: TrainConfig(threads=2))  # the loop
    eval_every: int = 4  # epochs between held-out evaluations (the last epoch always evaluates)
    render_tasks: int = 2  # render tasks in flight (one CPU each)
    learner_cpus: int = 2  # CPUs reserved for the Learner actor
    experiment: str = "pretrain-clip"  # MLflow experiment


def checkpoint_path(cfg: PretrainConfig) -> Path:
    """``<ELA_HOME>/checkpoints/clip/<name>-<hash>.pt``: where ``cfg``'s result is cached."""
    key = config_hash(
        {
            "format": FORMAT,  # a new checkpoint format is a new cache entry: old files are not read
            "clip": asdict(replace(cfg.clip, device="cpu")),
            "data": asdict(cfg.data),
            "train": asdict(cfg.train),
        }
    )
    return local_home() / "checkpoints" / "clip" / f"{cfg.clip.name}-{key}.pt"


def pretrain_clip(cfg: PretrainConfig, log: bool = True) -> tuple[Path, dict]:
    """Render, train, evaluate and save; returns (checkpoint path, final metrics). Needs Ray."""
    import ray

    from ela.platform.tracking import Tracker
    from ela.workers.clip.data import ensure_pairs
    from ela.workers.clip.learner import LearnerActor

    if cfg.clip.pretrained:
        raise ValueError(
            f"pretrain-clip trains from scratch: clip.pretrained must be '', got {cfg.clip.pretrained!r}"
        )
    out = checkpoint_path(cfg)
    home = str(local_home())
    with Tracker(cfg.experiment, run_name=out.stem) as tracker:
        tracker.log_config(cfg)
        t0 = time.monotonic()
        with tracker.stage("pairs"):
            counts = ensure_pairs(cfg.data, home, max_in_flight=cfg.render_tasks)
            tracker.log_metrics(
                {f"pairs_{k}": v for k, v in counts.items()} | {"render_s": time.monotonic() - t0}
            )
        _say(log, f"pairs: {counts} in {time.monotonic() - t0:.0f} s")
        learner = LearnerActor.options(num_cpus=cfg.learner_cpus).remote(cfg.clip, cfg.train, cfg.data, home)
        try:
            metrics: dict = {}
            t1 = time.monotonic()
            with tracker.stage("train"):
                for epoch in range(cfg.train.epochs):
                    step = ray.get(learner.fit_epoch.remote(epoch))
                    tracker.log_metrics(step, step=epoch)
                    if epoch == cfg.train.epochs - 1 or (
                        cfg.eval_every and (epoch + 1) % cfg.eval_every == 0
                    ):
                        metrics = ray.get(learner.evaluate.remote())
                        tracker.log_metrics(metrics, step=epoch)
                    _say(log, f"epoch {epoch}: loss {step['loss']:.3f} {_fmt(metrics)}")
            with tracker.stage("eval"):
                final = {**metrics, "loss": step["loss"], "train_s": time.monotonic() - t1}
                final["total_s"] = time.monotonic() - t0
                tracker.log_metrics(final)
                meta = {"metrics": final, "mlflow_run": tracker.run_id}
                path = ray.get(learner.save.remote(str(out), meta))
                tracker.log_text(json.dumps(final, indent=2), "metrics.json")
        finally:
            ray.kill(learner)
    _say(log, f"checkpoint {path}: {_fmt(final)}")
    return Path(path), final


def ensure_pretrained_clip(cfg: PretrainConfig | None = None, log: bool = True) -> str:
    """The sim-pretrained checkpoint of ``cfg`` (default: the embedded tiny CLIP); built on first use."""
    cfg = cfg or PretrainConfig()
    path = checkpoint_path(cfg)
    if path.is_file():
        return str(path)
    from ela.platform.cluster import connect

    os.environ.setdefault("MUJOCO_GL", "egl")  # render tasks of a local Ray inherit it
    connect(local_ok=True, num_cpus=max(cfg.render_tasks, cfg.learner_cpus))
    return str(pretrain_clip(cfg, log)[0])


def resolve_clip(clip: ClipConfig, cfg: PretrainConfig | None = None) -> ClipConfig:
    """``clip`` with ``pretrained="ela-sim"`` replaced by the sim-pretrained checkpoint's path.

    The one way every driver chooses the sim-pretrained CLIP: ``clip.pretrained=ela-sim`` (GST,
    PROGrasp) or ``model.clip.pretrained=ela-sim`` (CLIP-RT); the checkpoint is built on first use
    for ``clip``'s architecture and cached (``cfg``, default: the embedded pretraining).
    """
    if clip.pretrained != EMBEDDED:
        return clip
    base = cfg or PretrainConfig(clip=replace(clip, pretrained="", device="cpu"))
    return replace(clip, pretrained=ensure_pretrained_clip(base))


def clip_checkpoint(clip: ClipConfig, out: str, seed: int = 0) -> dict:
    """A job's CLIP written to ``out``: with ``pretrained=ela-sim`` a copy of the cached sim-pretrained
    checkpoint, else ``clip`` as configured (an open_clip tag, a file, or a random init seeded with
    ``seed``). Returns ``{"checkpoint": out}``, with ``pretrained_from`` (the cached file) for ela-sim."""
    import shutil

    import torch

    from ela.models.clip.model import create_clip, save_checkpoint

    if clip.pretrained == EMBEDDED:
        cached = resolve_clip(clip).pretrained
        Path(out).parent.mkdir(parents=True, exist_ok=True)  # beside the job's other checkpoints
        shutil.copyfile(cached, out)
        return {"checkpoint": str(out), "pretrained_from": cached}
    torch.manual_seed(seed)
    model, _, _ = create_clip(clip)
    return {"checkpoint": str(save_checkpoint(model, clip, out))}


def _fmt(metrics: dict) -> str:
    keys = ("i2t_r1", "i2t_r5", "t2i_r1", "t2i_r5", "zero_shot_acc")
    return " ".join(f"{k}={metrics[k]:.3f}" for k in keys if k in metrics)


def _say(log: bool, text: str) -> None:
    if log:
        print(text, flush=True)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("overrides", nargs="*", help="key=value config overrides (e.g. train.epochs=4)")
    parser.add_argument("--preset", default=None, help="a YAML preset of PretrainConfig")
    parser.add_argument(
        "--force", action="store_true", help="pretrain again even if the checkpoint is cached"
    )


def run(args: argparse.Namespace) -> int:
    cfg = load_config(PretrainConfig, args.preset, args.overrides)
    path = checkpoint_path(cfg)
    if path.is_file() and not args.force:
        print(f"cached: {path}")
        return 0
    from ela.platform.cluster import connect

    os.environ.setdefault("MUJOCO_GL", "egl")
    connect(local_ok=True, num_cpus=max(cfg.render_tasks, cfg.learner_cpus))
    pretrain_clip(cfg)
    return 0
