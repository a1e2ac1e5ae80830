"""The ``ela`` command line: one subcommand per module, imported only when it runs.

``ela --version`` reads the installed distribution's version. The ``--help`` of a config command
(one that takes ``key=value`` overrides of a config dataclass) lists its presets and keys, read from
the source without importing the command (orchestration/commands/help_text.py), so it takes a fraction
of a second instead of the 8-15 s that importing torch and ray costs. Every command's --flags also read
as ``key=value`` (orchestration/commands/key_value.py). ``ela gst``, ``ela prograsp`` and ``ela cliprt``
submit their job to the local cluster (orchestration/commands/jobs.py).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
from dataclasses import dataclass

from ela.orchestration.commands import key_value
from ela.platform.provenance import DISTRIBUTION


@dataclass(frozen=True)
class Command:
    """One subcommand: its module under ela.orchestration defines ``configure(parser)`` to add its
    arguments and ``run(args) -> int``."""

    module: str  # under ela.orchestration, e.g. "commands.cluster"
    help: str  # one line for ``ela --help``
    config: str = ""  # config commands: "ela.module:Class" of the key=value config (read for --help)
    presets: str = ""  # the pipeline whose orchestration/<presets>/conf/*.yaml `preset=NAME` picks


COMMANDS: dict[str, Command] = {
    "cluster": Command("commands.cluster", "start, stop or inspect the local Ray cluster"),
    "ui": Command("commands.ui", "open the MLflow UI on 127.0.0.1 against ela's tracking store"),
    "monitor": Command("commands.monitor", "live table of the telemetry streams on the zenoh bus"),
    "bench": Command(
        "bench.command", "speed benchmarks: each prints its figures and the ratio to its baseline"
    ),
    "teleop": Command("cliprt.teleop", "language teleoperation at a prompt: supervisions move the arm"),
    "collect": Command(
        "cliprt.collect", "scripted CLIP-RT collection over Ray (MCAP + index), then the STD fleet"
    ),
    "gst": Command(
        "commands.jobs",
        "GST (chapter 3) as a job on the local cluster: its log, run id and MLflow link (--local: here)",
        config="ela.orchestration.gst.config:GSTConfig",
        presets="gst",
    ),
    "prograsp": Command(
        "commands.jobs",
        "PROGrasp (chapter 4) as a job on the local cluster: its log, run id and MLflow link (--local: here)",
        config="ela.orchestration.prograsp.config:PrograspEvalConfig",
        presets="prograsp",
    ),
    "cliprt": Command(
        "commands.jobs",
        "the CLIP-RT ablation (chapter 5) as a job on the local cluster: its log, run id and MLflow link "
        "(--local: here)",
        config="ela.orchestration.cliprt.config:CliprtAblationConfig",
        presets="cliprt",
    ),
    "pretrain-clip": Command(
        "commands.pretrain_clip",
        "pretrain the tiny CLIP on the sim's image-caption pairs",
        config="ela.orchestration.commands.pretrain_clip:PretrainConfig",
        presets="commands",
    ),
    "probe-clip": Command(
        "commands.probe_clip",
        "the pretraining report's probes (colour, gripper, CLIP-RT steps) for any CLIP checkpoint",
        config="ela.orchestration.commands.probe_clip:ProbeClipConfig",
    ),
    "export": Command(
        "commands.export",
        "a collected CLIP-RT dataset in another format: `ela export lerobot RUN_DIR --out DIR`",
    ),
    "grasp": Command(
        "prograsp.grasp", "one interactive PROGrasp episode: answer the robot's questions, it grasps"
    ),
}


def version_text() -> str:
    """``ela <version> (<distribution>)`` of the installed distribution."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"ela {version(DISTRIBUTION)} ({DISTRIBUTION})"
    except PackageNotFoundError:
        return f"ela: the {DISTRIBUTION} distribution is not installed (./dev setup in the repo)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ela", description="ela: embodied language agents on Ray.")
    parser.add_argument("-V", "--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, command in COMMANDS.items():
        sub.add_parser(name, help=command.help, add_help=False)
    return parser


def _asks_help(args: list[str]) -> bool:
    """-h or --help among a command's own arguments (not after a ``--``)."""
    own = args[: args.index("--")] if "--" in args else args
    return "-h" in own or "--help" in own


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    if argv[0] in ("-V", "--version"):
        print(version_text())
        return 0
    name = argv[0]
    if name not in COMMANDS:
        parser.error(f"unknown command {name!r}; known: {', '.join(COMMANDS)}")
    command = COMMANDS[name]
    module_name = f"ela.orchestration.{command.module}"
    if command.config and _asks_help(argv[1:]):
        from ela.orchestration.commands.help_text import command_help

        print(command_help(f"ela {name}", command.help, module_name, command.config, command.presets), end="")
        return 0
    module = importlib.import_module(module_name)
    sub = argparse.ArgumentParser(prog=f"ela {name}", description=command.help, epilog=key_value.NOTE)
    sub.set_defaults(ela_command=name)  # a module serving several commands (commands.jobs) reads it
    module.configure(sub)
    args = sub.parse_args(key_value.as_flags(sub, argv[1:], functools.cache(lambda: _config_keys(command))))
    return int(module.run(args) or 0)


def _config_keys(command: Command) -> set[str]:
    """The top-level keys of a config command's dataclass (none for the others), read from the source."""
    if not command.config:
        return set()
    from ela.orchestration.commands.help_text import config_keys

    return {k.key.split(".")[0] for k in config_keys(command.config)}


if __name__ == "__main__":
    sys.exit(main())
