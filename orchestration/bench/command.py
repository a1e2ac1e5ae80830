"""``ela bench NAME``: benchmarks that print their figures and the ratio to a baseline measured in one run."""

from __future__ import annotations

import argparse
import importlib

from ela.orchestration.commands.key_value import NOTE, as_flags

# name -> (module under ela.orchestration.bench, one-line help). Each module defines
# ``configure(parser)`` and ``run(args) -> int``.
BENCHES: dict[str, tuple[str, str]] = {
    "bus": ("bus", "zenoh bus throughput: JSON and PNG frames, no subscriber vs slow subscriber"),
    "render": ("render", "MuJoCo offscreen frames per second against the default quality"),
    "gst": ("gst", "GST generation: key-value cache vs recompute, dialogs/s with 1 and 2 actors"),
    "clip": ("clip", "feature extraction images per second for 1 and 2 actors, batch sweep"),
    "clip-train": ("clip_train", "CLIP pretraining seconds per step of each candidate vs ela-tiny"),
    "std": ("std", "STD augmented instances per second, 1 and 2 workers; render, physics, IK shares"),
    "policy": ("policy", "CLIP-RT control steps per second: cached text embeddings vs the naive path"),
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(BENCHES), help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own options")


def run(args: argparse.Namespace) -> int:
    module_name, help_text = BENCHES[args.name]
    module = importlib.import_module(f"ela.orchestration.bench.{module_name}")
    sub = argparse.ArgumentParser(prog=f"ela bench {args.name}", description=help_text, epilog=NOTE)
    module.configure(sub)
    return int(module.run(sub.parse_args(as_flags(sub, args.rest))) or 0)  # its flags read key=value too
