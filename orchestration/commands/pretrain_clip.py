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
from ela.platform.checks import at_least
from ela.platform.config import load_config
from ela.platform.home import local_home
from ela.workers.clip.data import PairDataConfig
from ela.workers.clip.step_probe import StepProbeConfig, ensure_steps

EMBEDDED = "ela-sim"  # the ClipConfig.pretrained value that means "the sim-pretrained checkpoint"
# every ClipConfig.pretrained name of a sim pretraining -> its preset (orchestration/commands/conf/)
EMBEDDED_PRESETS = {EMBEDDED: None, f"{EMBEDDED}-long": "long"}
PRESETS = "commands"  # the preset folder of pretrain-clip: orchestration/commands/conf/


@dataclass
class PretrainConfig:
    clip: ClipConfig = field(default_factory=ClipConfig)  # the architecture; pretrained must be ""
    data: PairDataConfig = field(default_factory=PairDataConfig)  # rendered pairs
    train: TrainConfig = field(default_factory=TrainConfig)  # the loop (threads: the learner's CPUs)
    eval_every: int = at_least(
        0, default=4
    )  # epochs between held-out evaluations (the last epoch always evaluates)
    render_tasks: int = at_least(1, default=2)  # render tasks in flight (one CPU each)
    learner_cpus: int = at_least(1, default=2)  # CPUs reserved for the Learner actor
    experiment: str = "pretrain-clip"  # MLflow experiment
    # the final report's CLIP-RT step probe (probe.episodes=0: none); with the gripper probes it runs
    # after the last epoch only, periodic evaluations keep the cheap figures. Not part of the cache key
    probe: StepProbeConfig = field(default_factory=StepProbeConfig)


def checkpoint_path(cfg: PretrainConfig) -> Path:
    """``<ELA_HOME>/checkpoints/clip/<name>-<hash>.pt``: where ``cfg``'s result is cached."""
    key = config_hash(
        {
            "format": FORMAT,  # a new checkpoint format is a new cache entry: old files are not read
            # the init seeded by train.seed: checkpoints from before were one unseeded draw each
            "init": "seeded",
            "clip": asdict(replace(cfg.clip, device="cpu")),
            "data": asdict(cfg.data),
            # where and on how many threads it trains does not change what it learns: one cache entry
            "train": asdict(replace(cfg.train, threads=0, device="")),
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
            if cfg.probe.episodes:  # the final report's CLIP-RT steps, rendered now as Ray tasks
                counts["probe_steps"] = ensure_steps(cfg.probe, home, max_in_flight=cfg.render_tasks)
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
                    t_epoch = time.monotonic()
                    step = ray.get(learner.fit_epoch.remote(epoch))
                    tracker.log_metrics(step, step=epoch)
                    line = f"epoch {epoch + 1}/{cfg.train.epochs}: loss {step['loss']:.3f}"
                    if epoch == cfg.train.epochs - 1 or (
                        cfg.eval_every and (epoch + 1) % cfg.eval_every == 0
                    ):
                        last = epoch == cfg.train.epochs - 1  # the final report adds the costly probes
                        metrics = ray.get(learner.evaluate.remote(probe=cfg.probe if last else None))
                        tracker.log_metrics(metrics, step=epoch)
                        line += f" | held-out {_fmt(metrics)}"  # only on the epochs that evaluate
                    left = (time.monotonic() - t1) / (epoch + 1) * (cfg.train.epochs - epoch - 1)
                    _say(log, f"{line} ({time.monotonic() - t_epoch:.0f} s, about {left / 60:.0f} min left)")
            with tracker.stage("eval"):
                final = {**metrics, "loss": step["loss"], "train_s": time.monotonic() - t1}
                final["total_s"] = time.monotonic() - t0
                tracker.log_metrics(final)
                meta = {"metrics": final, "mlflow_run": tracker.run_id}
                path = ray.get(learner.save.remote(str(out), meta))
                tracker.log_text(json.dumps(final, indent=2), "metrics.json")
                tracker.log_text(probe_table(final), "probes.txt")
        finally:
            ray.kill(learner)
    _say(log, f"checkpoint {path}: {_fmt(final)}\n{probe_table(final)}")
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
    if clip.pretrained not in EMBEDDED_PRESETS:
        return clip
    base = cfg or pretrain_config(EMBEDDED_PRESETS[clip.pretrained], clip=replace(clip, pretrained=""))
    return replace(clip, pretrained=ensure_pretrained_clip(base))


def pretrain_config(preset: str | None = None, clip: ClipConfig | None = None) -> PretrainConfig:
    """The PretrainConfig of ``preset`` (a name in orchestration/commands/conf/, a YAML path, or None
    for the default) for the architecture ``clip`` (default: the embedded one), on the CPU."""
    cfg = load_config(PretrainConfig, _preset_file(preset))
    return cfg if clip is None else replace(cfg, clip=replace(clip, device="cpu"))


def _preset_file(preset: str | None) -> str | Path | None:
    """A preset name -> its file in orchestration/commands/conf/; a path (or None) as it is."""
    from ela.platform.config import preset_path

    if preset is None or "/" in preset or preset.endswith((".yaml", ".yml")):
        return preset
    return preset_path(PRESETS, preset)


def clip_checkpoint(clip: ClipConfig, out: str, seed: int = 0) -> dict:
    """A job's CLIP written to ``out``: with ``pretrained=ela-sim`` a copy of the cached sim-pretrained
    checkpoint, else ``clip`` as configured (an open_clip tag, a file, or a random init seeded with
    ``seed``). Returns ``{"checkpoint": out}``, with ``pretrained_from`` (the cached file) for ela-sim."""
    import shutil

    import torch

    from ela.models.clip.model import create_clip, save_checkpoint

    if clip.pretrained in EMBEDDED_PRESETS:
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


# issue 16's targets: (probe, metric, baseline: metric or chance 1/n, target, target is x baseline)
PROBE_ROWS = (
    ("crop category, zero-shot", "zero_shot_acc", "zero_shot_chance", 0.85, False),
    ("crop colour, zero-shot", "color_acc", "color_chance", 0.90, False),
    ("crop category, linear", "crop_category_probe", "crop_category_majority", None, False),
    ("crop colour, linear", "crop_color_probe", "crop_color_majority", None, False),
    ("gripper direction, linear", "gripper_dir_probe", "gripper_dir_majority", 0.80, False),
    ("gripper open, linear", "gripper_open_probe", "gripper_open_majority", None, False),
    ("image->text R@1", "i2t_r1", "1/n_candidates", 0.50, False),
    ("text->image R@1", "t2i_r1", "1/n_candidates", None, False),
    ("CLIP-RT step, linear", "cliprt_probe_acc", "cliprt_probe_majority", 2.0, True),
)


def probe_table(metrics: dict) -> str:
    """The probes of ``metrics`` as a text table: value, baseline (chance, or the majority answer for
    a linear probe), issue 16's target and whether it is met; a probe whose metric is absent reads
    "skipped" (no labels in the pairs, or not run: periodic evaluations, ``probe.episodes=0``)."""
    lines = [f"{'probe':<27} {'value':>6}  {'baseline':<14} {'target':<14} met"]
    for label, key, base_key, target, relative in PROBE_ROWS:
        n = metrics.get("n_candidates")
        base = (1.0 / n if n else None) if base_key == "1/n_candidates" else metrics.get(base_key)
        goal = "" if target is None else (f">= {target:g}x baseline" if relative else f">= {target:.2f}")
        if key not in metrics:
            lines.append(f"{label:<27} {'-':>6}  {'-':<14} {goal:<14} skipped")
            continue
        value = metrics[key]
        bar = None if target is None else (target * base if relative and base is not None else target)
        met = "-" if bar is None else ("yes" if value >= bar else "no")
        kind = "majority" if base_key.endswith("_majority") else "chance"
        base_text = "-" if base is None else f"{base:.3f} {kind}"
        lines.append(f"{label:<27} {value:>6.3f}  {base_text:<14} {goal:<14} {met}")
    return "\n".join(lines)


def _say(log: bool, text: str) -> None:
    if log:
        print(text, flush=True)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("overrides", nargs="*", help="key=value config overrides (e.g. train.epochs=4)")
    parser.add_argument(
        "--preset", default=None, help="a preset name (long, smoke) or a YAML file of PretrainConfig"
    )
    parser.add_argument(
        "--force", action="store_true", help="pretrain again even if the checkpoint is cached"
    )


def run(args: argparse.Namespace) -> int:
    cfg = load_config(PretrainConfig, _preset_file(args.preset), args.overrides)
    path = checkpoint_path(cfg)
    if path.is_file() and not args.force:
        print(f"cached: {path}")
        return 0
    from ela.platform.cluster import connect

    os.environ.setdefault("MUJOCO_GL", "egl")
    connect(local_ok=True, num_cpus=max(cfg.render_tasks, cfg.learner_cpus))
    pretrain_clip(cfg)
    return 0
