"""The ``ela`` front door: --version from the installed distribution, and the config commands' --help
read from the source (presets and keys, no torch or ray), checked against the imported dataclasses."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

from ela.orchestration.cli import COMMANDS, DISTRIBUTION, main
from ela.orchestration.commands.help_text import config_keys, static_configure
from ela.platform.config import list_presets

ROOT = Path(__file__).resolve().parents[2]
CONFIG_COMMANDS = [name for name, command in COMMANDS.items() if command.config]
HEAVY = ("torch", "ray", "mujoco", "mlflow", "open_clip", "zenoh")


def test_version_is_the_installed_distributions(capsys):
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert pyproject["name"] == DISTRIBUTION
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"ela {version(DISTRIBUTION)} ({DISTRIBUTION})"
    assert version(DISTRIBUTION) == pyproject["version"]


def test_there_are_config_commands():
    assert {"pretrain-clip", "gst", "prograsp", "cliprt"} <= set(CONFIG_COMMANDS)  # the jobs too


@pytest.mark.parametrize("name", CONFIG_COMMANDS)
def test_config_help_lists_presets_and_keys_without_torch_or_ray(name):
    code = (
        "import sys\nfrom ela.orchestration.cli import main\n"
        f"main([{name!r}, '--help'])\n"
        f"print('HEAVY', sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    # neither torch nor ray imported: that is what keeps --help under a second (importing them: 8-15 s)
    assert out.stdout.rstrip().endswith("HEAVY []"), out.stdout[-500:]
    assert f"usage: ela {name}" in out.stdout and "overrides" in out.stdout
    command = COMMANDS[name]
    assert f"keys of {command.config.partition(':')[2]}" in out.stdout
    if command.presets:
        assert "presets (preset=NAME" in out.stdout
        assert ", ".join(list_presets(command.presets)) in out.stdout


def test_pretrain_clip_help_shows_the_factorys_defaults(capsys):
    assert main(["pretrain-clip", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--force" in text and "--preset PRESET" in text  # its flags, from its configure()
    assert "  clip.name: str = 'ela-tiny'  # open_clip architecture name" in text
    assert "  train.threads: int = 0  # torch intra-op threads (0 = the CPUs the learner" in text
    assert "  train.device: str = ''  # torch device to train on" in text
    assert "  train: TrainConfig  # the loop" in text


def test_cliprt_help_shows_nested_sections_and_comments_above_a_field(capsys):
    assert main(["cliprt", "--help"]) == 0
    text = capsys.readouterr().out
    assert "  preset: str = 'default'" in text  # JobConfig's keys come first
    assert "  model.clip.pretrained: str = ''" in text
    assert "  model: CLIPRTConfig  # the CLIP-RT model: its backbone" in text  # a comment block above


def _literal(text: str):
    try:
        return True, ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return False, None


@pytest.mark.parametrize("name", CONFIG_COMMANDS)
def test_keys_read_from_the_source_are_the_dataclass_keys_and_defaults(name):
    from ela.platform.config import flatten

    module, _, cls_name = COMMANDS[name].config.partition(":")
    runtime = flatten(getattr(importlib.import_module(module), cls_name)())
    static = {k.key: k for k in config_keys(COMMANDS[name].config) if not k.section}
    # a dict-valued field is one key here and its entries there
    covered = {k for k in runtime if k in static or any(k.startswith(s + ".") for s in static)}
    assert covered == set(runtime), f"keys the help misses: {sorted(set(runtime) - covered)}"
    assert set(static) <= set(runtime) | {k.rpartition(".")[0] for k in runtime}
    checked = 0
    for key, entry in static.items():
        ok, value = _literal(entry.default)
        if ok and key in runtime:
            assert runtime[key] == value, (
                f"{key}: the help says {entry.default}, the dataclass has {runtime[key]!r}"
            )
            checked += 1
    assert checked > 0.8 * len(static)


def test_configure_is_compiled_alone_only_when_it_needs_nothing_but_argparse():
    import argparse

    light = static_configure("ela.orchestration.commands.pretrain_clip")
    real = importlib.import_module("ela.orchestration.commands.pretrain_clip").configure
    parsers = [argparse.ArgumentParser(prog="p"), argparse.ArgumentParser(prog="p")]
    light(parsers[0])
    real(parsers[1])
    assert parsers[0].format_help() == parsers[1].format_help()
    assert static_configure("ela.orchestration.commands.monitor") is None  # uses DEFAULT_CONNECT


def test_help_after_a_double_dash_belongs_to_the_entrypoint():
    from ela.orchestration.cli import _asks_help

    assert _asks_help(["preset=smoke", "--help"]) and _asks_help(["-h"])
    assert not _asks_help(["submit", "--", "python", "x.py", "--help"])
