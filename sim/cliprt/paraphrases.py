"""The paraphrase table: things people say for each of the 50 language actions of Fig. 5.3.

``sim/cliprt/data/paraphrases.yaml`` is keyed by the vocabulary's ids 0-49 (Fig. 5.3 order); each entry holds
the canonical text, the arm part of the action's delta (dx, dy, dz m; droll, dpitch, dyaw deg), the
gripper (0 closed, 1 open, null = unchanged) and the paraphrases. Every paraphrase reads back to its
action's delta with ``RuleTranslator`` (the tests check all of them).

The table was generated once from the templates of ``ela.sim.cliprt.paraphrase_gen`` and committed as data:
``python -m ela.sim.cliprt.paraphrase_gen [--seed 0] [--per-action 18]
[--out sim/cliprt/data/paraphrases.yaml]``.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import yaml

DEFAULT_PATH = Path(__file__).parent / "data" / "paraphrases.yaml"


@dataclass(frozen=True)
class ParaphraseEntry:
    """One vocabulary action and its paraphrases (arm: dx, dy, dz m; droll, dpitch, dyaw deg)."""

    id: int
    text: str
    arm: tuple[float, ...]
    gripper: float | None
    paraphrases: tuple[str, ...]


class Paraphrases:
    """Paraphrases per action id; ``load``, ``sample``, ``split``."""

    def __init__(self, entries: dict[int, ParaphraseEntry]) -> None:
        self.entries = dict(sorted(entries.items()))

    @classmethod
    def load(cls, path: str | Path | None = None) -> Paraphrases:
        """Read the table (default ``data/paraphrases.yaml`` here); errors name the file and the entry."""
        path = Path(path or DEFAULT_PATH)
        doc = yaml.safe_load(path.read_text())
        if not isinstance(doc, dict) or not isinstance(doc.get("actions"), dict):
            raise ValueError(f"{path}: expected a mapping with an 'actions' mapping of id -> entry")
        entries = {}
        for key, raw in doc["actions"].items():
            where = f"{path}: actions[{key!r}]"
            if not isinstance(key, int) or not isinstance(raw, dict):
                raise ValueError(f"{where}: expected an integer id mapping to an entry")
            missing = {"text", "arm", "gripper", "paraphrases"} - set(raw)
            if missing:
                raise ValueError(f"{where}: missing keys {sorted(missing)}")
            arm = tuple(float(v) for v in raw["arm"])
            if len(arm) != 6:
                raise ValueError(f"{where}.arm: expected 6 numbers (dx, dy, dz m; droll, dpitch, dyaw deg)")
            texts = tuple(str(t) for t in raw["paraphrases"])
            if not texts:
                raise ValueError(f"{where}.paraphrases: expected at least one paraphrase")
            gripper = None if raw["gripper"] is None else float(raw["gripper"])
            entries[key] = ParaphraseEntry(key, str(raw["text"]), arm, gripper, texts)
        return cls(entries)

    def write(self, path: str | Path) -> None:
        """Write the table as YAML (the layout ``load`` reads)."""
        actions = {}
        for e in self.entries.values():
            actions[e.id] = {"text": e.text, "arm": _Flow(e.arm), "gripper": e.gripper}
            actions[e.id]["paraphrases"] = list(e.paraphrases)
        header = (
            "# Paraphrases of the 50 Fig. 5.3 supervisions, from `python -m ela.sim.cliprt.paraphrase_gen`.\n"
        )
        body = yaml.dump({"actions": actions}, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=200)
        Path(path).write_text(header + body)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, action_id: int) -> ParaphraseEntry:
        try:
            return self.entries[action_id]
        except KeyError:
            raise KeyError(
                f"no paraphrases for action id {action_id}; known ids {list(self.entries)}"
            ) from None

    @property
    def total(self) -> int:
        """The number of paraphrases over all actions."""
        return sum(len(e.paraphrases) for e in self.entries.values())

    def sample(self, action_id: int, rng: random.Random | object) -> str:
        """One paraphrase of ``action_id``, drawn with ``rng`` (``random.Random`` or a numpy Generator)."""
        texts = self[action_id].paraphrases
        index = rng.integers(len(texts)) if hasattr(rng, "integers") else rng.randrange(len(texts))
        return texts[int(index)]

    def split(self, holdout_fraction: float, seed: int) -> tuple[Paraphrases, Paraphrases]:
        """(kept, held out): ``round(fraction * n)`` paraphrases of each action held out, >= 1 kept.

        The same seed gives the same split; the held-out table lacks actions with nothing held out.
        """
        if not 0.0 <= holdout_fraction < 1.0:
            raise ValueError(f"holdout_fraction={holdout_fraction}: expected a value in [0, 1)")
        rng = random.Random(seed)
        kept, held = {}, {}
        for aid, e in self.entries.items():
            order = list(e.paraphrases)
            rng.shuffle(order)
            n_held = min(round(holdout_fraction * len(order)), len(order) - 1)
            held_set = set(order[:n_held])
            keep = tuple(t for t in e.paraphrases if t not in held_set)
            kept[aid] = ParaphraseEntry(aid, e.text, e.arm, e.gripper, keep)
            if held_set:
                hold = tuple(t for t in e.paraphrases if t in held_set)
                held[aid] = ParaphraseEntry(aid, e.text, e.arm, e.gripper, hold)
        return Paraphrases(kept), Paraphrases(held)


class _Flow(tuple):
    """A tuple that YAML writes inline: ``[-0.2, 0.0, ...]``."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Flow, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))
