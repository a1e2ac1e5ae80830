"""Read an ela export with LeRobot's own ``LeRobotDataset`` and save what it returns (test_export_lerobot.py).

Runs in the LeRobot environment that ``./dev setup`` installs beside the venv (``<venv>/lerobot-check``
on PYTHONPATH: lerobot 0.4.x pins torch < 2.11, so it is installed without its pins). Usage:

    python lerobot_load.py DATASET_DIR OUT.npz

Every item goes through ``LeRobotDataset.__getitem__``: the parquet rows, the task lookup and, for
video features, LeRobot's query of the episode's span of the camera's file. Only the frame decoder is
swapped: LeRobot decodes with torchcodec (which needs the system's FFmpeg libraries, absent here) or
torchvision's VideoReader (gone from torchvision 0.29); this one decodes with PyAV under the same
contract: the frames at the queried timestamps, within LeRobot's tolerance, as float [N, 3, H, W] in [0, 1].
"""

from __future__ import annotations

import json
import sys

import av
import numpy as np
import torch
from lerobot.datasets import lerobot_dataset
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata


def decode_with_pyav(video_path, timestamps, tolerance_s, backend=None) -> torch.Tensor:
    with av.open(str(video_path)) as container:
        frames = [
            (float(f.pts * f.time_base), f.to_ndarray(format="rgb24")) for f in container.decode(video=0)
        ]
    times = np.array([t for t, _ in frames])
    out = []
    for ts in timestamps:
        nearest = int(np.argmin(np.abs(times - ts)))
        if abs(times[nearest] - ts) >= tolerance_s:
            raise RuntimeError(
                f"{video_path}: no frame within {tolerance_s} s of {ts} (nearest {times[nearest]})"
            )
        out.append(frames[nearest][1])
    return torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2).float() / 255.0


def main(root: str, out: str) -> None:
    lerobot_dataset.decode_video_frames = decode_with_pyav
    meta = LeRobotDatasetMetadata("ela/export", root=root)
    ds = LeRobotDataset("ela/export", root=root, video_backend="pyav")
    camera = meta.camera_keys[0]
    items = [ds[i] for i in range(len(ds))]
    np.savez(
        out,
        images=np.stack([(it[camera].numpy() * 255).round().astype(np.uint8) for it in items]),
        state=np.stack([it["observation.state"].numpy() for it in items]),
        action=np.stack([it["action"].numpy() for it in items]),
        action_id=np.array([int(it["action_id"]) for it in items]),
        episode_index=np.array([int(it["episode_index"]) for it in items]),
        frame_index=np.array([int(it["frame_index"]) for it in items]),
        timestamp=np.array([float(it["timestamp"]) for it in items]),
        task=np.array([it["task"] for it in items]),
        language_action=np.array([it["language_action"] for it in items]),
    )
    summary = {
        "total_episodes": meta.total_episodes,
        "total_frames": meta.total_frames,
        "fps": meta.fps,
        "camera_keys": meta.camera_keys,
        "video_keys": meta.video_keys,
        "num_episodes": ds.num_episodes,
        "len": len(ds),
        "stats_keys": sorted(meta.stats) if meta.stats else [],
        "episodes_sources": list(meta.episodes["ela/source"]),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
