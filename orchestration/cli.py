"""The ``ela`` command line: one subcommand per module, imported only when it runs."""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module under ela.orchestration, one-line help). Each module defines
# ``configure(parser)`` to add its arguments and ``run(args) -> int``.
COMMANDS: dict[str, tuple[str, str]] = {
    "cluster": ("commands.cluster", "start, stop or inspect the local Ray cluster"),
    "ui": ("commands.ui", "open the MLflow UI on 127.0.0.1 against ela's tracking store"),
    "monitor": ("commands.monitor", "live table of the telemetry streams on the zenoh bus"),
    "bench": ("bench.command", "speed benchmarks: each prints its figures and the ratio to its baseline"),
    "teleop": ("cliprt.teleop", "language teleoperation at a prompt: supervisions move the arm"),
    "collect": ("cliprt.collect", "scripted CLIP-RT collection over Ray (MCAP + index), then the STD fleet"),
    "cliprt": ("cliprt_ablation", "the CLIP-RT ablation study in this process (jobs: ray job submit)"),
    "pretrain-clip": ("commands.pretrain_clip", "pretrain the tiny CLIP on the sim's image-caption pairs"),
    "grasp": ("prograsp.grasp", "one interactive PROGrasp episode: answer the robot's questions, it grasps"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ela", description="ela: embodied language agents on Ray.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    name = argv[0]
    if name not in COMMANDS:
        parser.error(f"unknown command {name!r}; known: {', '.join(COMMANDS)}")
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(f"ela.orchestration.{module_name}")
    sub = argparse.ArgumentParser(prog=f"ela {name}", description=help_text)
    module.configure(sub)
    args = sub.parse_args(argv[1:])
    return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
