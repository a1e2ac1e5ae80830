"""``ela probe-clip <checkpoint.pt> [key=value]``: the pretraining report's probes for any CLIP checkpoint.

Loads the checkpoint (``load_clip``: its own architecture), renders what the probes need once (the
pairs of ``data`` and the CLIP-RT step set of ``probe``, as Ray tasks, cached in the run store), then
prints the probe table of ``pretrain-clip`` (value, baseline, issue 16's target) and logs the figures
to the MLflow experiment ``probe-clip``, one run per checkpoint: the way candidate architectures are
compared on equal terms.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ela.platform.config import load_config
from ela.platform.home import local_home
from ela.workers.clip.data import PairDataConfig
from ela.workers.clip.step_probe import StepProbeConfig


@dataclass
class ProbeClipConfig:
    data: PairDataConfig = field(default_factory=PairDataConfig)  # pairs probed: the default pretraining's
    probe: StepProbeConfig = field(default_factory=StepProbeConfig)  # the CLIP-RT step set
    max_candidates: int = 100  # held-out scenes that retrieval ranks among
    device: str = "cpu"  # torch device the checkpoint is loaded onto
    render_tasks: int = 2  # render tasks in flight (one CPU each) when pairs or steps are missing
    experiment: str = "probe-clip"  # MLflow experiment; "" = print the table only


def ensure_probe_data(cfg: ProbeClipConfig, home: str | None = None) -> None:
    """Render the pairs and the step set ``cfg`` probes with, where missing (Ray must be initialized)."""
    from ela.workers.clip.data import ensure_pairs
    from ela.workers.clip.step_probe import ensure_steps

    ensure_pairs(cfg.data, home, max_in_flight=cfg.render_tasks)
    if cfg.probe.episodes:
        ensure_steps(cfg.probe, home, max_in_flight=cfg.render_tasks)


def probe_checkpoint(checkpoint: str | Path, cfg: ProbeClipConfig, home: str | None = None) -> dict:
    """The probe figures of the CLIP at ``checkpoint`` (workers/clip/learner.py ``probe_clip``), read
    from the run store of ``home``; the pairs must be rendered, a missing step set renders here."""
    from ela.models.clip.model import load_clip
    from ela.workers.clip.learner import probe_clip

    model, _, tokenizer, _ = load_clip(checkpoint, cfg.device)
    return probe_clip(model, tokenizer, cfg.data, home, cfg.probe, cfg.max_candidates)


def log_probes(checkpoint: str | Path, cfg: ProbeClipConfig, metrics: dict, table: str) -> str:
    """One MLflow run of ``cfg.experiment`` named after the checkpoint: the config, the checkpoint
    path, the metrics and the table (``probes.txt``). Returns the run id."""
    from ela.platform.tracking import Tracker

    with Tracker(cfg.experiment, run_name=Path(checkpoint).stem) as tracker:
        tracker.log_config(cfg)
        tracker.log_params({"checkpoint": str(Path(checkpoint).resolve())})
        tracker.log_metrics(metrics)
        tracker.log_text(json.dumps(metrics, indent=2), "metrics.json")
        tracker.log_text(table, "probes.txt")
        return tracker.run_id


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a CLIP checkpoint file (ela pretrain-clip writes them)")
    parser.add_argument("overrides", nargs="*", help="key=value config overrides (e.g. probe.episodes=40)")


def run(args: argparse.Namespace) -> int:
    from ela.orchestration.commands.pretrain_clip import probe_table
    from ela.platform.cluster import connect

    cfg = load_config(ProbeClipConfig, None, args.overrides)
    if not Path(args.checkpoint).is_file():
        print(f"ela probe-clip: checkpoint {args.checkpoint} does not exist", file=sys.stderr)
        return 1
    home = str(local_home())
    os.environ.setdefault("MUJOCO_GL", "egl")  # render tasks of a local Ray inherit it
    connect(local_ok=True, num_cpus=max(1, cfg.render_tasks))
    ensure_probe_data(cfg, home)
    metrics = probe_checkpoint(args.checkpoint, cfg, home)
    table = probe_table(metrics)
    print(f"{args.checkpoint}\n{table}")
    if cfg.experiment:
        print(f"MLflow run {log_probes(args.checkpoint, cfg, metrics, table)} ({cfg.experiment})")
    return 0
