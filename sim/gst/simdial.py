"""SimDial: gold visual dialogs about rendered scenes, written by a simulated human questioner and a
truthful answerer from the scene graph (the embedded stand-in for VisDial, chapter 3).

Each round knows its truth as a :class:`Fact` (kind + canonical value), so answer options can be
scored for dense relevance and generated answers judged against the scene (the automated version of
the human evaluation of §3.7). The graph is the dict of ``Scene.graph()``: objects with id, name,
category, color, size, position, visible; relations; table; lighting.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from ela.platform.visdial import NUM_OPTIONS, DenseAnnotation, Dialog, Round

HIDDEN_BELOW = 0.2  # visible fraction under which the answerer says it can't tell
NUMBERS = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten"]
COLORS = ["red", "green", "blue", "yellow", "orange", "purple", "pink", "white", "black", "gray", "brown"]
SIZES = ["small", "medium", "large"]
SIZE_WORDS = {"small": ["small", "it's small", "pretty small", "quite small"],
              "medium": ["medium", "medium sized", "it's medium sized", "average size"],
              "large": ["large", "it's big", "quite large", "pretty big"]}  # fmt: skip
LIGHTING = ["bright", "dim", "warm"]


@dataclass(frozen=True)
class Fact:
    """What a true answer says: ``kind`` is yesno, count, color, category, size, object, table, light or
    unknown; ``value`` the canonical value (``"yes"``, ``"2"``, ``"red"``, ``"mug"``, ``"red mug"``)."""

    kind: str
    value: str


def label(category: str) -> str:
    """A category as words: toy_car → toy car."""
    return category.replace("_", " ")


def plural(category: str) -> str:
    word = label(category)
    if word.endswith(("s", "x", "ch", "sh")):
        return word if word.endswith(("dice", "glasses", "scissors")) else word + "es"
    if word.endswith("y") and word[-2:-1] not in "aeiou":
        return word[:-1] + "ies"
    return word if word in ("dice",) else word + "s"


def phrase(fact: Fact, rng: random.Random) -> str:
    """One way a person would say ``fact``."""
    return rng.choice(_phrasings(fact))


def _phrasings(fact: Fact) -> list[str]:
    v = fact.value
    if fact.kind == "yesno":
        if v == "yes":
            return ["yes", "yes, there is", "yes it is", "yep", "i think so, yes"]
        return ["no", "no, there isn't", "no it is not", "nope", "i don't think so"]
    if fact.kind == "count":
        word = NUMBERS[int(v)] if int(v) < len(NUMBERS) else v
        return [v, word, f"{word} of them", f"there are {word}", f"i see {v}"]
    if fact.kind == "object" and v == "nothing":
        return ["nothing", "there is nothing there", "no, nothing"]
    templates = {
        "color": ["{}", "it is {}", "it's {}", "{} i think", "looks {}"],
        "category": ["a {}", "it's a {}", "looks like a {}", "{}"],
        "object": ["a {}", "the {}", "there is a {}", "i see a {}"],
        "table": ["{}", "the table is {}", "it's {}", "a {} table"],
        "light": ["{}", "it's quite {}", "the lighting is {}", "fairly {}"],
    }
    if fact.kind == "size":
        return SIZE_WORDS.get(v, [v])
    if fact.kind == "unknown":
        return ["i can't tell", "hard to say", "i cannot see it well", "not sure"]
    return [t.format(label(v)) for t in templates[fact.kind]]


def relevance(truth: Fact, option: Fact) -> float:
    """Dense relevance of an option: 1 for an answer equivalent to the truth, 0.5 for a partly right
    one (a count off by one, an object of the right category or colour), 0 otherwise."""
    if option == truth:
        return 1.0
    if option.kind != truth.kind:
        return 0.0
    if truth.kind == "count":
        return 0.5 if abs(int(option.value) - int(truth.value)) == 1 else 0.0
    if truth.kind == "object" and "nothing" not in (truth.value, option.value):
        t, o = truth.value.split(" ", 1), option.value.split(" ", 1)
        return 0.5 if t[0] == o[0] or t[-1] == o[-1] else 0.0
    if truth.kind == "size" and {truth.value, option.value} in ({"small", "medium"}, {"medium", "large"}):
        return 0.5
    return 0.0


class SimQuestioner:
    """A simulated human questioner: asks varied, scene-grounded questions, with pronoun follow-ups."""

    def __init__(self, graph: dict, categories: list[str], rng: random.Random):
        self.graph, self.rng = graph, rng
        self.objects = list(graph["objects"])
        present = {o["category"] for o in self.objects}
        self.absent = sorted(set(categories) - present) or ["elephant"]
        self.focus: dict | None = None  # the object "it" refers to

    def ask(self) -> tuple[str, Fact]:
        """The next question and the truthful answer's fact."""
        rng = self.rng
        kinds = ["exist", "count", "color", "category", "size", "left", "right", "relation", "table", "light"]
        if self.focus is not None:
            kinds += ["it_color", "it_size", "it_near"] * 2
        kind = rng.choice(kinds)
        return getattr(self, f"_q_{kind}")()

    def _pick(self) -> dict:
        self.focus = self.rng.choice(self.objects)
        return self.focus

    def _seen(self, obj: dict) -> bool:
        return obj.get("visible", 1.0) >= HIDDEN_BELOW

    def _q_exist(self):
        if self.rng.random() < 0.5:
            obj = self._pick()
            q = self.rng.choice(["is there a {}?", "do you see a {}?", "can you see any {}?"])
            return q.format(label(obj["category"])), Fact("yesno", "yes") if self._seen(obj) else Fact(
                "unknown", "unknown"
            )
        cat = self.rng.choice(self.absent)
        return self.rng.choice(["is there a {}?", "do you see a {}?"]).format(label(cat)), Fact("yesno", "no")

    def _q_count(self):
        if self.rng.random() < 0.3:
            n = sum(self._seen(o) for o in self.objects)
            return self.rng.choice(
                ["how many objects are there?", "how many things are on the table?"]
            ), Fact("count", str(n))
        cat = self._pick()["category"]
        n = sum(self._seen(o) for o in self.objects if o["category"] == cat)
        return self.rng.choice(["how many {} are there?", "how many {} can you see?"]).format(
            plural(cat)
        ), Fact("count", str(n))

    def _color_of(self, obj: dict) -> Fact:
        return Fact("color", obj["color"]) if self._seen(obj) else Fact("unknown", "unknown")

    def _q_color(self):
        obj = self._pick()
        q = self.rng.choice(["what color is the {}?", "what colour is the {}?", "which color is the {}?"])
        return q.format(label(obj["category"])), self._color_of(obj)

    def _q_it_color(self):
        return self.rng.choice(["what color is it?", "and its colour?"]), self._color_of(self.focus)

    def _q_category(self):
        obj = self._pick()
        same_color = [o for o in self.objects if o["color"] == obj["color"]]
        if len(same_color) > 1:
            return self._q_color()
        truth = Fact("category", obj["category"]) if self._seen(obj) else Fact("unknown", "unknown")
        return self.rng.choice(["what is the {} object?", "what is the {} thing?"]).format(
            obj["color"]
        ), truth

    def _size_of(self, obj: dict) -> Fact:
        return Fact("size", obj["size"]) if self._seen(obj) else Fact("unknown", "unknown")

    def _q_size(self):
        obj = self._pick()
        q = self.rng.choice(["is the {} big or small?", "how big is the {}?", "what size is the {}?"])
        return q.format(label(obj["category"])), self._size_of(obj)

    def _q_it_size(self):
        return self.rng.choice(["is it big?", "how big is it?"]), self._size_of(self.focus)

    def _neighbour(self, obj: dict, relation: str) -> Fact:
        """The nearest object that stands in ``relation`` to ``obj`` (e.g. left of it)."""
        ids = [
            r["subject"]
            for r in self.graph.get("relations", [])
            if r["relation"] == relation and r["object"] == obj["id"]
        ]
        cands = [o for o in self.objects if o["id"] in ids and self._seen(o)]
        if not cands:
            return Fact("object", "nothing")

        def dist(o):
            return sum((a - b) ** 2 for a, b in zip(o["position"], obj["position"], strict=False))

        return Fact("object", min(cands, key=dist)["name"])

    def _q_left(self):
        obj = self._pick()
        return f"what is to the left of the {label(obj['category'])}?", self._neighbour(obj, "left of")

    def _q_right(self):
        obj = self._pick()
        return f"what is to the right of the {label(obj['category'])}?", self._neighbour(obj, "right of")

    def _q_it_near(self):
        rel = self.rng.choice(["left of", "right of", "behind", "in front of"])
        q = {"left of": "what is left of it?", "right of": "what is to the right of it?",
             "behind": "what is behind it?", "in front of": "what is in front of it?"}[rel]  # fmt: skip
        return q, self._neighbour(self.focus, rel)

    def _q_relation(self):
        if len(self.objects) < 2:
            return self._q_exist()
        a, b = self.rng.sample(self.objects, 2)
        self.focus = a
        rel = self.rng.choice(["left of", "right of", "behind", "in front of"])
        holds = any(
            r == {"subject": a["id"], "relation": rel, "object": b["id"]}
            for r in self.graph.get("relations", [])
        )
        q = f"is the {label(a['category'])} {rel} the {label(b['category'])}?"
        return q, Fact("yesno", "yes" if holds else "no")

    def _q_table(self):
        q = self.rng.choice(["what color is the table?", "what does the table look like?"])
        return q, Fact("table", self.graph["table"]["color"])

    def _q_light(self):
        q = self.rng.choice(["how is the lighting?", "is the room bright?", "is it bright or dim?"])
        return q, Fact("light", self.graph["lighting"])


def distractor_facts(truth: Fact, graph: dict, categories: list[str]) -> list[Fact]:
    """Facts of the same kind as the truth (plausible for the question type) plus some of other kinds."""
    same = {
        "yesno": [Fact("yesno", v) for v in ("yes", "no")],
        "count": [Fact("count", str(n)) for n in range(0, 9)],
        "color": [Fact("color", c) for c in COLORS],
        "category": [Fact("category", c) for c in categories],
        "size": [Fact("size", s) for s in SIZES],
        "object": [Fact("object", f"{c} {label(k)}") for c in COLORS for k in categories[:12]]
        + [Fact("object", "nothing")],
        "table": [Fact("table", c) for c in COLORS],
        "light": [Fact("light", v) for v in LIGHTING],
        "unknown": [Fact("unknown", "unknown")],
    }
    others = [f for kind, facts in same.items() if kind != truth.kind for f in facts]
    return same[truth.kind] + others


def answer_options(truth: Fact, gold: str, graph: dict, categories: list[str], rng: random.Random):
    """100 answer options with the gold answer among them → (options, gt_index, option facts).

    Half or more of the options share the question's answer type, so that many are plausible.
    """
    options, facts = [gold], [truth]
    seen = {gold}
    pool = distractor_facts(truth, graph, categories)
    same_kind = [f for f in pool if f.kind == truth.kind]
    tries = 0
    while len(options) < NUM_OPTIONS and tries < 20_000:
        tries += 1
        fact = rng.choice(same_kind if rng.random() < 0.6 else pool)
        text = phrase(fact, rng)
        if text not in seen:
            seen.add(text)
            options.append(text)
            facts.append(fact)
    while len(options) < NUM_OPTIONS:  # a tiny vocabulary: pad with numbered filler that is never right
        options.append(f"option {len(options)}")
        facts.append(Fact("filler", str(len(options))))
    order = list(range(NUM_OPTIONS))
    rng.shuffle(order)
    return [options[i] for i in order], order.index(0), [facts[i] for i in order]


def make_dialog(graph: dict, image_id: int, caption: str, categories: list[str], seed: int, rounds: int = 10):
    """A gold SimDial dialog → (Dialog, the facts per round, the option facts per round)."""
    rng = random.Random(seed)
    questioner = SimQuestioner(graph, categories, rng)
    asked: set[str] = set()
    dialog = Dialog(image_id=image_id, caption=caption)
    truths, option_facts = [], []
    while len(dialog.rounds) < rounds:
        question, truth = questioner.ask()
        if question in asked and rng.random() < 0.9:  # people rarely repeat themselves
            continue
        asked.add(question)
        gold = phrase(truth, rng)
        options, gt_index, facts = answer_options(truth, gold, graph, categories, rng)
        dialog.rounds.append(Round(question=question, answer=gold, options=options, gt_index=gt_index))
        truths.append(truth)
        option_facts.append(facts)
    return dialog, truths, option_facts


def dense_annotation(image_id: int, round_index: int, truth: Fact, facts: list[Fact]) -> DenseAnnotation:
    """Dense relevance for one round (0-based ``round_index``; stored 1-based as in VisDial)."""
    return DenseAnnotation(image_id, round_index + 1, [relevance(truth, f) for f in facts])


def dense_annotations(image_id: int, truths: list[Fact], facts: list[list[Fact]]) -> list[DenseAnnotation]:
    """Dense relevance on every round of a dialog (``make_dialog``'s truths and option facts): SimDial
    knows each round's truth, so no round goes unannotated (VisDial annotates one per dialog)."""
    return [
        dense_annotation(image_id, t, truth, f)
        for t, (truth, f) in enumerate(zip(truths, facts, strict=True))
    ]


def judge(truth: Fact, answer: str) -> bool:
    """Whether a free-form ``answer`` states ``truth`` (for judging generated answers against the scene)."""
    words = answer.lower().replace(",", " ").replace(".", " ").split()
    if truth.kind == "yesno":
        positive = bool({"yes", "yep", "yeah"} & set(words)) or answer.lower().startswith("i think so")
        negative = bool({"no", "nope", "not", "isn't", "don't"} & set(words))
        return positive and not negative if truth.value == "yes" else negative and not positive
    if truth.kind == "count":
        n = int(truth.value)
        said = {str(i) for i in range(20)} | set(NUMBERS)
        stated = [w for w in words if w in said]
        return bool(stated) and all(w in (str(n), NUMBERS[min(n, 10)]) for w in stated)
    if truth.kind == "unknown":
        return any(p in answer.lower() for p in ("can't tell", "cannot", "not sure", "hard to say"))
    if truth.kind == "object" and truth.value == "nothing":
        return "nothing" in words
    if truth.kind == "size":
        return any(w in answer.lower() for w in SIZE_WORDS[truth.value] + [truth.value]) or (
            truth.value == "large" and "big" in words
        )
    return all(w in words for w in label(truth.value).split())


_COUNT_ALL = ("how many objects are there?", "how many things are on the table?")
_TABLE = ("what color is the table?", "what does the table look like?")
_LIGHT = ("how is the lighting?", "is the room bright?", "is it bright or dim?")
_RELATIONS = ("left of", "right of", "behind", "in front of")


def truth_of(question: str, graph: dict, categories: list[str]) -> Fact | None:
    """The true answer to a question phrased as the simulated questioner phrases them, from the scene
    graph; None for a question it cannot judge (free-form, ambiguous, or a pronoun follow-up)."""
    import re

    q = " ".join(question.lower().replace("colour", "color").split())
    q = re.sub(r"\s+\?", "?", q)
    asker = SimQuestioner(graph, categories, random.Random(0))
    by_label = {label(c): c for c in categories} | {plural(c): c for c in categories}

    def unique(label: str) -> dict | None:
        cat = by_label.get(label)
        found = [o for o in asker.objects if o["category"] == cat]
        return found[0] if len(found) == 1 else None

    if q in _COUNT_ALL:
        return Fact("count", str(sum(asker._seen(o) for o in asker.objects)))
    if q in _TABLE:
        return Fact("table", graph["table"]["color"])
    if q in _LIGHT:
        return Fact("light", graph["lighting"])
    if m := re.fullmatch(r"(?:is there a|do you see a|can you see any) (.+)\?", q):
        cat = by_label.get(m[1])
        if cat is None:
            return None
        found = [o for o in asker.objects if o["category"] == cat]
        if not found:
            return Fact("yesno", "no")
        return Fact("yesno", "yes") if any(asker._seen(o) for o in found) else Fact("unknown", "unknown")
    if m := re.fullmatch(r"how many (.+) (?:are there|can you see)\?", q):
        cat = by_label.get(m[1])
        return None if cat is None else Fact("count", str(sum(asker._seen(o) for o in asker.objects
                                                              if o["category"] == cat)))  # fmt: skip
    if m := re.fullmatch(r"(?:what|which) color is the (.+)\?", q):
        obj = unique(m[1])
        return None if obj is None else asker._color_of(obj)
    if m := re.fullmatch(r"what is the (\w+) (?:object|thing)\?", q):
        found = [o for o in asker.objects if o["color"] == m[1]]
        if len(found) != 1:
            return None
        return Fact("category", found[0]["category"]) if asker._seen(found[0]) else Fact("unknown", "unknown")
    if m := re.fullmatch(r"(?:is the (.+) big or small|how big is the (.+)|what size is the (.+))\?", q):
        obj = unique(next(g for g in m.groups() if g))
        return None if obj is None else asker._size_of(obj)
    if m := re.fullmatch(r"what is to the (left|right) of the (.+)\?", q):
        obj = unique(m[2])
        return None if obj is None else asker._neighbour(obj, f"{m[1]} of")
    if m := re.fullmatch(r"is the (.+?) (left of|right of|behind|in front of) the (.+)\?", q):
        a, b = unique(m[1]), unique(m[3])
        if a is None or b is None or a is b:
            return None
        holds = {"subject": a["id"], "relation": m[2], "object": b["id"]} in graph.get("relations", [])
        return Fact("yesno", "yes" if holds else "no")
    return None
