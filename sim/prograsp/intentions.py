"""The IM-Dial-sim intention table (PROGrasp §4.3): intention-oriented instructions and the object
categories that satisfy them, read from ``sim/prograsp/data/intentions.yaml``.

An intention ("thirsty") has several phrasings ("I am thirsty.", "My throat is so dry.") and the
categories an object must have to satisfy it (bottle, can, cup, ...). The table also names the
held-out categories of the test-unseen split. Every category is checked against
``ela.sim.world.objects.CATEGORIES``; an error names the file, the intention and the unknown category.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from ela.sim.world.objects import CATEGORIES

DEFAULT_PATH = Path(__file__).parent / "data" / "intentions.yaml"
MIN_CATEGORIES = 2  # an intention needs two or more categories present in CATEGORIES


class IntentionTableError(ValueError):
    """An intention table that does not follow the layout of sim/prograsp/data/intentions.yaml."""


@dataclass(frozen=True)
class Intention:
    """One intention: its id, the ways a user says it and the categories that satisfy it."""

    id: str  # short name, e.g. "thirsty"
    phrasings: tuple[str, ...]  # instructions that express it, none naming a category
    categories: tuple[str, ...]  # keys of CATEGORIES whose objects satisfy it
    verb: str | None = None  # "drink from": fits every category, for "Do you want to <verb> the ...?"

    def satisfied_by(self, category: str) -> bool:
        """Whether an object of ``category`` satisfies this intention."""
        return category in self.categories


@dataclass(frozen=True)
class IntentionTable:
    """The whole table: the intentions in file order and the held-out (test-unseen) categories."""

    intentions: tuple[Intention, ...]
    held_out: frozenset[str]  # categories kept out of every split but test-unseen
    path: str = ""  # the file it was read from, for messages

    def get(self, intention_id: str) -> Intention:
        """The intention ``intention_id``; an unknown id lists the known ones."""
        for it in self.intentions:
            if it.id == intention_id:
                return it
        known = ", ".join(it.id for it in self.intentions)
        raise KeyError(f"{self.path}: no intention {intention_id!r}; known intentions: {known}")

    def seen_categories(self) -> list[str]:
        """Categories that train, val, test-seen and test-cluttered scenes may contain, sorted."""
        return sorted(set(CATEGORIES) - self.held_out)

    def for_split(self, unseen: bool) -> list[Intention]:
        """Intentions usable in a split: with a held-out category (``unseen``) or with a seen one."""
        if unseen:
            return [it for it in self.intentions if any(c in self.held_out for c in it.categories)]
        return [it for it in self.intentions if any(c not in self.held_out for c in it.categories)]


def load_intentions(path: str | Path | None = None) -> IntentionTable:
    """Read and validate an intention table (default ``sim/prograsp/data/intentions.yaml``).

    Raises :class:`IntentionTableError` naming the file, the intention and the offending key or
    category (unknown categories, fewer than two categories, no phrasing, a duplicate id).
    """
    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise IntentionTableError(f"{path}: no such file") from None
    except yaml.YAMLError as err:
        raise IntentionTableError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("intentions"), list):
        raise IntentionTableError(f"{path}: expected a mapping with an 'intentions' list")
    intentions = [_parse_intention(path, i, raw) for i, raw in enumerate(doc["intentions"])]
    ids = [it.id for it in intentions]
    for it in intentions:
        if ids.count(it.id) > 1:
            raise IntentionTableError(f"{path}: intention id {it.id!r} appears more than once")
    held_out = doc.get("held_out", [])
    if not isinstance(held_out, list):
        raise IntentionTableError(f"{path}: 'held_out' must be a list of categories, got {held_out!r}")
    used = {c for it in intentions for c in it.categories}
    for c in held_out:
        if c not in CATEGORIES:
            raise IntentionTableError(
                f"{path}: held_out: unknown category {c!r}; known categories: {', '.join(sorted(CATEGORIES))}"
            )
        if c not in used:
            raise IntentionTableError(f"{path}: held_out: category {c!r} satisfies no intention")
    return IntentionTable(tuple(intentions), frozenset(held_out), str(path))


def _parse_intention(path: Path, index: int, raw: object) -> Intention:
    where = f"{path}: intentions[{index}]"
    if not isinstance(raw, dict) or not isinstance(raw.get("id"), str):
        raise IntentionTableError(f"{where}: expected a mapping with a string 'id'")
    where = f"{path}: intention {raw['id']!r}"
    cats, phrasings = raw.get("categories"), raw.get("phrasings")
    if not isinstance(cats, list) or not all(isinstance(c, str) for c in cats):
        raise IntentionTableError(f"{where}: 'categories' must be a list of category names, got {cats!r}")
    for c in cats:
        if c not in CATEGORIES:
            raise IntentionTableError(
                f"{where}: unknown category {c!r}; known categories: {', '.join(sorted(CATEGORIES))}"
            )
    if len(set(cats)) < MIN_CATEGORIES:
        raise IntentionTableError(f"{where}: needs at least {MIN_CATEGORIES} distinct categories, got {cats}")
    if (
        not isinstance(phrasings, list)
        or not phrasings
        or not all(isinstance(p, str) and p.strip() for p in phrasings)
    ):
        raise IntentionTableError(
            f"{where}: 'phrasings' must be a non-empty list of strings, got {phrasings!r}"
        )
    verb = raw.get("verb")
    if verb is not None and not isinstance(verb, str):
        raise IntentionTableError(f"{where}: 'verb' must be a string, got {verb!r}")
    return Intention(str(raw["id"]), tuple(phrasings), tuple(cats), verb)
