"""``key=value`` for every ``ela`` command's flags: ``ela collect episodes=3 image_size=64`` reads as
``ela collect --episodes=3 --image-size=64``.

The config commands take ``key=value`` overrides of a config dataclass; the others had ``--flags``
only. Rather than two styles, each ``key=value`` whose key names one of the command's flags (``_`` or
``.`` for ``-``: ``image_size``, ``llm.base_url``) becomes that flag, and the flags keep working as
they are. A switch (``--force``) takes a boolean: ``force=true`` sets it, ``force=false`` leaves it
off. A config key of the same name wins, so ``preset=smoke`` stays an override where the config has
a ``preset``. Tokens after ``--``, and values of flags given as ``--flag value``, are left alone.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence

TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off", "")
NOTE = (
    "Every --flag also reads as key=value: --image-size 64 as image_size=64, a switch --force as force=true."
)


def _name(option: str) -> str:
    return option.lstrip("-").replace("_", "-")


def _long_options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """``image-size`` -> the action of ``--image-size``, for every long option but --help."""
    return {
        _name(o): a
        for a in parser._actions
        for o in a.option_strings
        if o.startswith("--") and not isinstance(a, argparse._HelpAction)
    }


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next((dict(a.choices) for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})


def _values_taken(action: argparse.Action | None) -> int:
    """How many following tokens a flag written without ``=`` consumes (0 when unsure)."""
    if action is None or action.nargs in ("?", "*", "+", argparse.REMAINDER):
        return 0
    return 1 if action.nargs is None else int(action.nargs)


def as_flags(
    parser: argparse.ArgumentParser,
    argv: Sequence[str],
    config_keys: Callable[[], set[str]] = set,
) -> list[str]:
    """``argv`` with each ``key=value`` naming a flag of ``parser`` (or of the sub-command chosen in
    ``argv``) rewritten as ``--flag=value``. ``config_keys()``: the top-level config keys, which keep
    their ``key=value`` form (asked only when a key also names a flag). A switch's value that is not
    a boolean exits with a usage error naming it."""
    options, subs = _long_options(parser), _subparsers(parser)
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token == "--":
            return out + list(argv[i:])
        if token.startswith("-"):
            taken = 0 if "=" in token else _values_taken(options.get(_name(token)))
            out += argv[i : i + 1 + taken]
            i += 1 + taken
            continue
        if token in subs:
            return [*out, token, *as_flags(subs[token], argv[i + 1 :], config_keys)]
        key, eq, value = token.partition("=")
        action = options.get(key.replace("_", "-").replace(".", "-")) if eq else None
        if action is None or key.split(".")[0] in config_keys():
            out.append(token)
        elif action.nargs == 0:  # a switch: store_true and the like
            if value.strip().lower() not in TRUE + FALSE:
                parser.error(f"{token}: --{_name(key)} is a switch, expected {key}=true or {key}=false")
            if value.strip().lower() in TRUE:
                out.append(max(action.option_strings, key=len))
        else:
            out.append(f"{max(action.option_strings, key=len)}={value}")
        i += 1
    return out
