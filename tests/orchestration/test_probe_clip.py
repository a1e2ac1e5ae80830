"""The probe table every CLIP pretraining prints, and ``ela probe-clip`` on a checkpoint (no Ray: the
pairs are written into the store by hand, the step probe is off)."""

from __future__ import annotations

import numpy as np
import torch

from ela.models.clip.model import ClipConfig, create_clip, save_checkpoint
from ela.orchestration.commands.pretrain_clip import PretrainConfig, checkpoint_path, probe_table
from ela.orchestration.commands.probe_clip import ProbeClipConfig, log_probes, probe_checkpoint
from ela.platform.config import load_config
from ela.platform.store import RunStore
from ela.workers.clip.data import PairDataConfig, encode_pairs, pairs_run_id
from ela.workers.clip.step_probe import StepProbeConfig


def _row(table: str, label: str) -> list[str]:
    return next(line for line in table.splitlines() if line.startswith(label)).split()


def test_probe_table_shows_value_baseline_target_and_whether_it_is_met():
    metrics = {"zero_shot_acc": 0.9, "zero_shot_chance": 1 / 58, "i2t_r1": 0.2, "n_candidates": 100}
    metrics |= {"cliprt_probe_acc": 0.5, "cliprt_probe_majority": 0.2, "gripper_open_probe": 0.7}
    metrics |= {"gripper_open_majority": 0.5, "crop_category_probe": 0.95, "crop_category_majority": 0.04}
    table = probe_table(metrics)
    assert table.splitlines()[0].split() == ["probe", "value", "baseline", "target", "met"]
    assert _row(table, "crop category")[-6:] == ["0.900", "0.017", "chance", ">=", "0.85", "yes"]
    assert _row(table, "image->text R@1")[-6:] == ["0.200", "0.010", "chance", ">=", "0.50", "no"]
    assert _row(table, "CLIP-RT step")[-7:] == ["0.500", "0.200", "majority", ">=", "2x", "baseline", "yes"]
    assert _row(table, "gripper open")[-4:] == ["0.700", "0.500", "majority", "-"]  # no target
    assert _row(table, "crop category, linear")[-4:] == ["0.950", "0.040", "majority", "-"]  # the tower alone
    assert _row(table, "crop colour, linear")[-1] == "skipped"
    assert _row(table, "crop colour")[-2:] == ["0.90", "skipped"]  # no colour labels
    assert _row(table, "gripper direction")[-1] == "skipped"


def test_probe_config_is_a_pretraining_key_outside_its_cache_key(ela_home):
    cfg = load_config(PretrainConfig, None, ["probe.episodes=40", "probe.tasks=[pick_up,push_to]"])
    assert cfg.probe == StepProbeConfig(episodes=40, tasks=["pick_up", "push_to"])
    assert checkpoint_path(cfg) == checkpoint_path(PretrainConfig())  # probing never retrains


def test_probe_clip_reports_any_checkpoint_and_logs_one_mlflow_run(ela_home):
    data = PairDataConfig(n_train_scenes=8, n_eval_scenes=8, scenes_per_shard=10)
    rng = np.random.default_rng(0)
    store = RunStore(pairs_run_id(data), str(ela_home))
    for split in ("train", "eval"):
        pairs = []
        for s in range(8):
            image = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
            gripper = {"dir": ["left", "right"][s % 2], "open": bool(s % 3)}
            common = {"image": image, "captions": ["c"], "scene": s}
            pairs.append({**common, "kind": "scene", "category": "", "color": "", "gripper": gripper,
                          "canonical": f"{split} scene {s}"})  # fmt: skip
            pairs.append({**common, "kind": "crop", "category": "apple", "color": "red", "gripper": None,
                          "canonical": "a red apple"})  # fmt: skip
        store.write_shard(split, 0, encode_pairs(pairs), "npz")
    torch.manual_seed(0)
    model, _, _ = create_clip(ClipConfig())
    path = save_checkpoint(model, ClipConfig(), ela_home / "candidate.pt")
    cfg = ProbeClipConfig(data=data, probe=StepProbeConfig(episodes=0))
    metrics = probe_checkpoint(path, cfg, str(ela_home))
    assert metrics["n_candidates"] == 8 and metrics["n_color"] == 8 and metrics["gripper_dir_n"] == 8
    assert not any(k.startswith("cliprt_") for k in metrics)  # probe.episodes=0: no step probe
    table = probe_table(metrics)
    assert _row(table, "CLIP-RT step")[-1] == "skipped" and _row(table, "crop colour")[-1] in ("yes", "no")
    run_id = log_probes(path, cfg, metrics, table)
    from ela.platform.tracking import Tracker

    run = Tracker(cfg.experiment, run_id=run_id).client.get_run(run_id)
    assert run.data.metrics["gripper_dir_probe"] == metrics["gripper_dir_probe"]
    assert run.data.params["checkpoint"] == str(path.resolve()) and run.info.run_name == "candidate"
