"""``ela bench render``: MuJoCo offscreen frames per second on a typical scene (the arm and 5
objects), the fast ``RenderConfig`` against MuJoCo's default offscreen quality, both measured in
this run, at 128x128 and 224x224, for RGB and RGB + depth.

A frame is the scene update, the render and the read-back (and the depth conversion). Figures are
frames per CPU second of this process (= frames/s on one dedicated core, robust to other load on
the machine) and frames per wall second, each the best of ``--repeats`` batches. ``--ablate``
also measures the fast settings with one of them put back to MuJoCo's default at a time.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, replace

from rich.console import Console
from rich.table import Table


@dataclass
class BenchRenderConfig:
    """What the render benchmark measures; defaults take about a minute on a laptop core."""

    frames: int = 300  # frames per batch with the fast settings (MuJoCo's default gets a tenth, >= 10)
    repeats: int = 3  # batches per figure; the best one counts
    sizes: tuple[int, ...] = (128, 224)  # square image sizes, pixels
    seed: int = 1  # scene seed
    n_objects: int = 5  # objects on the table


def configure(parser: argparse.ArgumentParser) -> None:
    d = BenchRenderConfig()
    parser.add_argument("--frames", type=int, default=d.frames, help="frames per batch (fast settings)")
    parser.add_argument("--repeats", type=int, default=d.repeats, help="batches per figure, best counts")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(d.sizes), help="image sizes, pixels")
    parser.add_argument("--seed", type=int, default=d.seed, help="scene seed")
    parser.add_argument("--ablate", action="store_true", help="also put back one default setting at a time")


def _scene(cfg: BenchRenderConfig, size: int):
    from ela.sim.world.scene import build_scene, random_scene_spec

    spec = random_scene_spec(cfg.seed, n_objects=(cfg.n_objects, cfg.n_objects))
    return build_scene(spec, with_arm=True, image_size=size)


def measure(rc, cfg: BenchRenderConfig, size: int, depth: bool, frames: int) -> tuple[float, float]:
    """(frames per CPU second, frames per wall second) with RenderConfig ``rc``, best of cfg.repeats."""
    from ela.sim.world.render import Renderer

    scene = _scene(cfg, size)  # a fresh model: a renderer writes its settings into the model
    with Renderer(scene.model, size, size, rc) as renderer:
        for _ in range(5):
            renderer.render(scene.data, "front", depth)
        best_cpu = best_wall = 0.0
        for _ in range(cfg.repeats):
            cpu, wall = time.process_time(), time.perf_counter()
            for _ in range(frames):
                renderer.render(scene.data, "front", depth)
            best_cpu = max(best_cpu, frames / max(time.process_time() - cpu, 1e-9))
            best_wall = max(best_wall, frames / max(time.perf_counter() - wall, 1e-9))
    return best_cpu, best_wall


def _ablations(fast) -> dict[str, object]:
    """The fast settings with one put back to MuJoCo's default."""
    return {
        "fast": fast,
        "+ shadows": replace(fast, shadows=True),
        "+ 4x multisampling": replace(fast, offsamples=4),
        "+ reflections": replace(fast, reflections=True),
        "+ 28 slices, 16 stacks": replace(fast, numslices=28, numstacks=16),
        "+ 4 quads per side": replace(fast, numquads=4),
    }


def run(args: argparse.Namespace) -> int:
    from ela.sim.world.render import RenderConfig

    cfg = BenchRenderConfig(frames=args.frames, repeats=args.repeats, sizes=tuple(args.sizes), seed=args.seed)
    slow_frames = max(10, cfg.frames // 10)
    console = Console()
    console.print(
        f"[bold]ela bench render[/]: scene seed {cfg.seed}, arm + {cfg.n_objects} objects, front camera; "
        f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS')}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}; "
        f"{cfg.frames} frames per batch (default quality {slow_frames}), best of {cfg.repeats}"
    )
    goal = None  # fast RGB frames per CPU second at 128x128, against the >= 500 goal
    table = Table(title="frames per second (per CPU second | per wall second)")
    for col in ("size", "mode", "MuJoCo default", "fast", "ratio (CPU)", "ratio (wall)"):
        table.add_column(col, justify="right")
    for size in cfg.sizes:
        for depth in (False, True):
            slow = measure(RenderConfig(quality="default"), cfg, size, depth, slow_frames)
            fast = measure(RenderConfig(), cfg, size, depth, cfg.frames)
            if size == 128 and not depth:
                goal = fast[0]
            table.add_row(
                f"{size}x{size}",
                "RGB + depth" if depth else "RGB",
                f"{slow[0]:.0f} | {slow[1]:.0f}",
                f"{fast[0]:.0f} | {fast[1]:.0f}",
                f"{fast[0] / slow[0]:.1f}x",
                f"{fast[1] / slow[1]:.1f}x",
            )
    console.print(table)
    if goal is not None:
        verdict = "[green]met[/]" if goal >= 500 else "[red]missed[/]"
        console.print(f"goal >= 500 RGB frames/s at 128x128 on one core: {goal:.0f} -> {verdict}")
    if args.ablate:
        size = cfg.sizes[0]
        abl = Table(title=f"each fast setting put back to MuJoCo's default, {size}x{size} RGB")
        for col in ("settings", "frames / CPU s", "frames / wall s", "vs fast (CPU)"):
            abl.add_column(col, justify="right")
        base = None
        for name, rc in _ablations(RenderConfig()).items():
            frames = cfg.frames if name in ("fast", "+ 4 quads per side", "+ reflections") else slow_frames
            cpu, wall = measure(rc, cfg, size, False, frames)
            base = base or cpu
            abl.add_row(name, f"{cpu:.0f}", f"{wall:.0f}", f"{cpu / base:.2f}x")
        console.print(abl)
    return 0
