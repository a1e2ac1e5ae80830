"""``ela bench policy``: CLIP-RT control steps per second, cached text embeddings against the naive path.

For each model in ``--models`` (random init, nothing is downloaded) both policies run over the same
frames: :class:`Policy` encodes the 50 action texts once per model and the instruction once per
episode; :class:`NaivePolicy` encodes all of them at every step, as the paper describes closed-loop
control. Only the policy step is timed (image in, action id out): the frames are rendered by the
simulator beforehand. Both must choose the same actions; the table says whether they did.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from ela.models.clip.model import ClipConfig
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.policy import NaivePolicy, Policy


@dataclass
class PolicyTiming:
    """One policy over the frames: how long it took and what it chose."""

    seconds: float  # wall time of reset + all steps, s
    steps: int  # frames scored
    choices: list[int]  # the action id chosen per frame

    @property
    def rate(self) -> float:
        """Control steps per second."""
        return self.steps / self.seconds


def render_frames(task_name: str, steps: int, size: int, seed: int) -> tuple[list[np.ndarray], str, str]:
    """(frames, instruction, source): ``steps`` frames of ``task_name`` driven by its scripted
    teleoperator, ``size`` pixels square; seeded noise frames if the simulator cannot render here."""
    try:
        from ela.sim.tasks import make_task
        from ela.sim.tasks.episode import build_task_scene, names_graph

        task = make_task(task_name)
        scene, arm = build_task_scene(task, seed, image_size=size)
        instruction = task.instruction(names_graph(scene))
        frames = []
        for _ in range(steps):
            frames.append(scene.render()[0])
            if not task.success(scene):
                arm.apply(task.teleop(scene, arm).delta)
        scene.close()
        return frames, instruction, f"MuJoCo, task {task_name!r}, seed {seed}"
    except Exception as e:  # a machine without EGL still gets a benchmark of the model step
        rng = np.random.default_rng(seed)
        frames = [rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(steps)]
        return frames, "pick up the red mug", f"seeded noise (rendering failed: {type(e).__name__}: {e})"


def time_policy(policy: Policy, instruction: str, frames: list[np.ndarray], warmup: int = 2) -> PolicyTiming:
    """Warm up on ``warmup`` frames, then time one episode: ``reset`` plus one ``act`` per frame."""
    policy.reset(instruction)
    for frame in frames[:warmup]:
        policy.act(frame)
    start = time.perf_counter()
    policy.reset(instruction)
    choices = [policy.act(frame) for frame in frames]
    return PolicyTiming(time.perf_counter() - start, len(frames), choices)


def build_model(name: str, device: str, seed: int) -> CLIPRT:
    """A randomly initialized CLIP-RT on ``name`` (ela-tiny at 128 px, others at their own size)."""
    torch.manual_seed(seed)
    image_size = 128 if name.startswith("ela-tiny") else 0
    return CLIPRT(CLIPRTConfig(clip=ClipConfig(name=name, image_size=image_size, device=device)))


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=10, help="control steps timed per policy (default 10)")
    parser.add_argument(
        "--models",
        default="ela-tiny,ViT-B-32",
        help="comma-separated open_clip names (default ela-tiny,ViT-B-32)",
    )
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's own)")
    parser.add_argument(
        "--task", default="pick_up", help="sim task whose frames are scored (default pick_up)"
    )
    parser.add_argument("--size", type=int, default=224, help="rendered frame side, pixels (default 224)")
    parser.add_argument("--seed", type=int, default=0, help="scene and model seed (default 0)")


def run(args: argparse.Namespace) -> int:
    if args.steps < 1:
        raise SystemExit(f"--steps={args.steps}: expected at least 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    console = Console()
    vocabulary = Vocabulary.default()
    texts = vocabulary.texts
    frames, instruction, source = render_frames(args.task, args.steps, args.size, args.seed)
    table = Table(title=f"ela bench policy  ({args.steps} steps, K={len(texts)} actions, {args.device})")
    for column in ("model", "cached steps/s", "naive steps/s", "speed-up (cached/naive)", "same choices"):
        table.add_column(column, justify="left" if column == "model" else "right")
    all_same = True
    for name in [m.strip() for m in args.models.split(",") if m.strip()]:
        model = build_model(name, args.device, args.seed)
        with torch.inference_mode():
            cached = time_policy(Policy(model, vocabulary), instruction, frames)
            naive = time_policy(NaivePolicy(model, vocabulary), instruction, frames)
        same = sum(a == b for a, b in zip(cached.choices, naive.choices, strict=True))
        all_same &= same == len(frames)
        table.add_row(
            name,
            f"{cached.rate:.2f}",
            f"{naive.rate:.2f}",
            f"{cached.rate / naive.rate:.1f}x",
            f"{'yes' if same == len(frames) else 'NO'} ({same}/{len(frames)})",
        )
        del model
    console.print(table)
    console.print(
        "Timed: the policy step only (uint8 frame in, action id out; the cached episode includes its one "
        f"reset). Frames were rendered beforehand: {source}. Instruction: {instruction!r}. "
        f"torch threads: {torch.get_num_threads()}."
    )
    return 0 if all_same else 1
