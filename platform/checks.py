"""Value ranges of config fields, stated beside each field and checked once a config is built.

A field states its range with one of the constructors below in place of its plain default (it
becomes a dataclass field whose metadata holds a :class:`Range`); :func:`validate` walks a built
config (a tree of dataclasses, lists and dicts) and raises a ConfigError naming the dotted key, the
value and the range. Every float in the tree must be finite, whether its field states a range or not.
``load_config`` calls it, so every command and job checks its whole config before any work starts.

    iterations: int = at_least(1, default=3)  # GST iterations
    gold_fraction: float = fraction(default=1.0)  # share of the gold training dialogs used
    tau: float = above(0, default=50.0)  # the PPL threshold τ
    epsilons: list[float] = non_empty(above(0), factory=lambda: [0.05, 0.1])  # FGSM ε, each > 0
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, replace
from typing import Any

RANGE = "range"  # the metadata key of a field's Range


@dataclass(frozen=True)
class Range:
    """The values a field takes: numbers between ``low`` and ``high`` (each bound included unless
    open; None: unbounded), and for lists or strings, whether they may be empty. A list's items take
    the bounds."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False  # ``low`` itself is out of range
    high_open: bool = False  # ``high`` itself is out of range
    non_empty: bool = False  # a list or string must hold at least one item

    def holds(self, value: float) -> bool:
        """Whether the number ``value`` lies within the bounds (NaN never does)."""
        if self.low is not None and not (value > self.low if self.low_open else value >= self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def bounds(self) -> str:
        """The bounds in words: ``>= 1``, ``> 0``, ``in (0, 1]``; "" when unbounded."""
        if self.low is not None and self.high is not None:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"in {left}{self.low}, {self.high}{right}"
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {self.low}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {self.high}"
        return ""


def _declare(rule: Range, default: Any, factory: Any) -> Any:
    """The dataclass field with ``default`` (or ``factory``) and ``rule``; the bare Range without either
    (the items of :func:`non_empty`)."""
    if default is MISSING and factory is MISSING:
        return rule
    return dataclasses.field(default=default, default_factory=factory, metadata={RANGE: rule})


def between(low: float, high: float, low_open: bool = False, high_open: bool = False, *,
            default: Any = MISSING, factory: Any = MISSING) -> Any:  # fmt: skip
    """A number in [low, high] (a bound is left out when ``*_open``)."""
    return _declare(Range(low, high, low_open, high_open), default, factory)


def at_least(low: float, *, default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A number >= ``low`` (of an integer field: an integer >= ``low``)."""
    return _declare(Range(low=low), default, factory)


def above(low: float, *, default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A number > ``low`` (a learning rate: ``above(0, default=1e-4)``)."""
    return _declare(Range(low=low, low_open=True), default, factory)


def fraction(*, default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A share of something, in (0, 1]."""
    return between(0, 1, low_open=True, default=default, factory=factory)


def probability(*, default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A probability or a mixing weight such as λ, in [0, 1]."""
    return between(0, 1, default=default, factory=factory)


def non_empty(items: Range | None = None, *, default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A list (or string) with at least one item; ``items`` (a bare rule such as ``above(0)``) bounds
    each item."""
    return _declare(replace(items or Range(), non_empty=True), default, factory)


def validate(cfg: Any) -> Any:
    """``cfg`` if every value of its tree lies in its field's range and every float is finite; else a
    ConfigError at the first one that does not, naming its dotted key, the value and the range."""
    _walk("", cfg, None)
    return cfg


def _walk(key: str, value: Any, rule: Range | None) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            _walk(f"{key}.{f.name}" if key else f.name, getattr(value, f.name), f.metadata.get(RANGE))
        return
    if isinstance(value, list | tuple | str) and rule is not None and rule.non_empty and not value:
        _fail(key, value, rule)
    if isinstance(value, list | tuple):
        item = replace(rule, non_empty=False) if rule is not None else None
        for i, v in enumerate(value):
            _walk(f"{key}.{i}", v, item)
    elif isinstance(value, Mapping):
        for k, v in value.items():
            _walk(f"{key}.{k}", v, None)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        finite = not isinstance(value, float) or math.isfinite(value)
        if not finite or (rule is not None and not rule.holds(value)):
            _fail(key, value, rule)


def _expected(value: Any, rule: Range | None) -> str:
    """What the key takes, in words: "an integer >= 1", "a finite number in (0, 1]", "a non-empty list"."""
    bounds = rule.bounds() if rule is not None else ""
    if isinstance(value, list | tuple):
        return "a non-empty list" + (f" of numbers {bounds}" if bounds else "")
    if isinstance(value, str):
        return "a non-empty string"
    kind = "an integer" if isinstance(value, int) else "a finite number"
    return f"{kind} {bounds}".rstrip()


def _fail(key: str, value: Any, rule: Range | None) -> None:
    from ela.platform.config import ConfigError  # config.py imports this module

    expected = _expected(value, rule)
    raise ConfigError(f"{key}={value!r}: expected {expected}", key=key, value=value, expected=expected)
