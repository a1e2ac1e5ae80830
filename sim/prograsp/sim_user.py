"""The simulated user and the simulated questioner of IM-Dial-sim (PROGrasp §4.3, §4.4.1).

The user knows the target object and answers the robot's free-form questions truthfully, in varied
free form ("yes please", "No, the kiwi seems better for me", "not that one, I'd rather have the blue
can"). It reads a question for the object it is about: a category ("the bottle"), a colour ("the red
one"), a size, a position word (left, right, front, back, middle), a landmark ("the can next to the
bowl", "the cup behind the book") or a combination, resolved against the scene graph
(``Scene.graph()``: objects with id, category, color, size, position; the relations "left of", "right
of", "behind", "in front of", "on" of sim/world/perception.py). A position word or a landmark narrows the
objects that fit the rest of the question to the one that stands out (left of all the others,
nearest to the landmark); where none does, the question stays ambiguous. A question it cannot resolve
to one object gets a "which one do you mean?" answer, unless every object it could mean is not the
target (then "no" is the truth).

The questioner asks about one candidate region with a description the user resolves to exactly that
object ("Do you want the red can?", "How about the bottle on the left?").
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Iterable
from dataclasses import dataclass

from ela.sim.world.objects import CATEGORIES, COLORS

COLOR_WORDS = {**{c: c for c in COLORS}, "gray": "grey"}  # word -> colour name of the graph
SIZE_WORDS = {"small": "small", "little": "small", "tiny": "small", "medium": "medium",
              "large": "large", "big": "large"}  # fmt: skip
POSITION_WORDS = {"left": "left", "leftmost": "left", "right": "right", "rightmost": "right",
                  "front": "front", "closest": "front", "nearest": "front", "back": "back",
                  "rear": "back", "farthest": "back", "furthest": "back", "middle": "middle",
                  "center": "middle", "centre": "middle"}  # fmt: skip
POSITION_PHRASES = {"left": "on the left", "right": "on the right", "front": "in the front",
                    "back": "at the back", "middle": "in the middle"}  # fmt: skip
# word sequences that relate the object to a landmark ("the cup next to the bowl") -> relation of the graph
RELATION_PHRASES = {("next", "to"): "near", ("close", "to"): "near", ("near",): "near", ("beside",): "near",
                    ("to", "the", "left", "of"): "left of", ("on", "the", "left", "of"): "left of",
                    ("left", "of"): "left of", ("to", "the", "right", "of"): "right of",
                    ("on", "the", "right", "of"): "right of", ("right", "of"): "right of",
                    ("in", "front", "of"): "in front of", ("behind",): "behind", ("on", "top", "of"): "on",
                    ("on",): "on"}  # fmt: skip
RELATION_WORDS = {"near": "next to", "left of": "left of", "right of": "right of",
                  "in front of": "in front of", "behind": "behind", "on": "on"}  # fmt: skip
NEAR_RATIO = 0.7  # "next to": the nearest object counts when the second nearest is this much farther
EXTREME_RELATION = {"left": "left of", "right": "right of", "front": "in front of", "back": "behind"}
SYNONYMS = {"smartphone": "phone", "cellphone": "phone", "mobile phone": "phone", "tissues": "tissue_box",
            "tissue": "tissue_box", "duck": "rubber_duck", "car": "toy_car", "controller": "game_controller",
            "gamepad": "game_controller", "headset": "headphones", "carton": "milk_carton",
            "milk": "milk_carton", "die": "dice", "cube": "block", "doughnut": "donut",
            "tape measure": "tape", "soda can": "can"}  # fmt: skip
# "can" is the noun only after one of these words (else it is the verb: "Can I get you ...?")
CAN_NOUN_AFTER = {"the", "a", "that", "this", "any", "another", "soda", "tin", "one", "other", *COLOR_WORDS,
                  *SIZE_WORDS}  # fmt: skip
YES_OPENERS = ("yes", "yep", "yeah", "exactly", "sure", "that's it", "that's the one")
NO_OPENERS = ("no", "nope", "not", "nah")


def label(category: str) -> str:
    """The noun of a category as people say it ("toy_car" -> "toy car")."""
    return category.replace("_", " ")


def _plural(word: str) -> str:
    if word == "mouse":
        return "mice"
    if word.endswith(("s", "x", "ch", "sh")):
        return word if word in ("dice", "headphones", "scissors", "glasses") else word + "es"
    if word.endswith("y") and word[-2:-1] not in "aeiou":
        return word[:-1] + "ies"
    return word + "s"


def _vocabulary() -> dict[tuple[str, ...], str]:
    """Word sequences that name a category (label, plural, synonyms) -> category."""
    vocab: dict[tuple[str, ...], str] = {}
    for phrase, cat in [(label(c), c) for c in CATEGORIES] + list(SYNONYMS.items()):
        words = phrase.split()
        vocab[tuple(words)] = cat
        vocab[tuple(words[:-1] + [_plural(words[-1])])] = cat
    return vocab


VOCAB = _vocabulary()
_MAX_PHRASE = max(len(k) for k in VOCAB)


@dataclass(frozen=True)
class Mention:
    """What a question says about the object it is about; None for what it leaves open."""

    categories: tuple[str, ...] = ()  # every category named, in order
    colors: tuple[str, ...] = ()  # every colour named
    size: str | None = None  # small | medium | large
    position: str | None = None  # left | right | front | back | middle
    relation: str | None = None  # near | left of | right of | in front of | behind | on (the landmark)
    landmark: Mention | None = None  # what the object is in that relation to

    @property
    def empty(self) -> bool:
        return not (self.categories or self.colors or self.size or self.position)

    def head(self) -> Mention:
        """The mention without its position word and landmark."""
        return Mention(self.categories, self.colors, self.size)


def parse_mention(text: str) -> Mention:
    """The categories, colours, size, position word and landmark ("next to the bowl") of a question
    (case and punctuation ignored)."""
    words = re.findall(r"[a-z']+", text.lower())
    for i in range(1, len(words)):
        for phrase, relation in RELATION_PHRASES.items():
            n = len(phrase)
            if tuple(words[i : i + n]) == phrase and _parse_words(words[:i]).categories:
                landmark = _parse_words(words[i + n :])
                if landmark.categories and landmark.position is None:
                    head = _parse_words(words[:i])
                    return Mention(head.categories, head.colors, head.size, head.position, relation, landmark)
    return _parse_words(words)


def _parse_words(words: list[str]) -> Mention:
    cats, colors, size, position = [], [], None, None
    i = 0
    while i < len(words):
        match = next(
            (n for n in range(min(_MAX_PHRASE, len(words) - i), 0, -1) if tuple(words[i : i + n]) in VOCAB),
            0,
        )
        w = words[i]
        nxt = words[i + 1] if i + 1 < len(words) else ""
        if w == "orange" and (
            nxt in ("one", "ones", "coloured", "colored") or _starts_category(words, i + 1)
        ):
            match = 0  # the colour: "the orange can", "the orange one"
        if w == "can" and match == 1 and (i == 0 or words[i - 1] not in CAN_NOUN_AFTER):
            match = 0  # the verb: "Can I get you ...?"
        if match:
            cats.append(VOCAB[tuple(words[i : i + match])])
            i += match
            continue
        if w in COLOR_WORDS:
            colors.append(COLOR_WORDS[w])
        elif w in SIZE_WORDS:
            size = SIZE_WORDS[w]
        elif w in POSITION_WORDS:
            position = POSITION_WORDS[w]
        i += 1
    return Mention(tuple(cats), tuple(colors), size, position)


def _starts_category(words: list[str], i: int) -> bool:
    return any(tuple(words[i : i + n]) in VOCAB for n in range(1, _MAX_PHRASE + 1) if i + n <= len(words))


def resolve(mention: Mention, graph: dict) -> list[dict]:
    """The graph objects ``mention`` may mean: those of its category, colour and size, narrowed to the
    one at its position when one object of them is left of (right of, ...) all the others. More than one
    object back means the mention is ambiguous; none, that nothing in the scene fits it."""
    if len(set(mention.categories)) > 1 or len(set(mention.colors)) > 1:  # "the can or the cup"
        return [
            o
            for o in graph["objects"]
            if (not mention.categories or o["category"] in mention.categories)
            and (not mention.colors or o["color"] in mention.colors)
        ]
    objs = [
        o
        for o in graph["objects"]
        if (not mention.categories or o["category"] == mention.categories[0])
        and (not mention.colors or o["color"] == mention.colors[0])
        and (mention.size is None or o["size"] == mention.size)
    ]
    rels = {(r["subject"], r["relation"], r["object"]) for r in graph.get("relations", [])}
    if mention.position is not None and len(objs) >= 2:
        objs = _at_position(objs, mention.position, rels) or objs
    if mention.landmark is not None and len(objs) >= 2:
        landmarks = resolve(mention.landmark, graph)
        if len(landmarks) == 1:
            objs = _related(objs, mention.relation, landmarks[0], rels) or objs
    return objs


def _related(objs: list[dict], relation: str, landmark: dict, rels: set) -> list[dict]:
    """The objects of ``objs`` in ``relation`` to ``landmark`` ("near": the nearest one, when clearly
    nearer than the others); [] when none is."""
    others = [o for o in objs if o["id"] != landmark["id"]]
    if relation != "near":
        return [o for o in others if (o["id"], relation, landmark["id"]) in rels]
    dist = sorted((math.dist(o["position"][:2], landmark["position"][:2]), k) for k, o in enumerate(others))
    if len(dist) == 1 or (dist and dist[0][0] < NEAR_RATIO * dist[1][0]):
        return [others[dist[0][1]]]
    return []


def _at_position(objs: list[dict], position: str, rels: set) -> list[dict]:
    """The one object of ``objs`` at ``position`` ([] when no single object is)."""
    ids = [o["id"] for o in objs]
    if position == "middle":
        if len(objs) < 3:
            return []
        found = [
            o
            for o in objs
            if any((b, "left of", o["id"]) in rels for b in ids)
            and any((b, "right of", o["id"]) in rels for b in ids)
        ]
    else:
        rel = EXTREME_RELATION[position]
        found = [o for o in objs if all((o["id"], rel, b) in rels for b in ids if b != o["id"])]
    return found if len(found) == 1 else []


def describe(obj: dict, graph: dict, rng: random.Random, perceivable: float = 0.0) -> str | None:
    """A phrase ("red can", "bottle on the left", "one on the right") that the user resolves to
    ``obj`` and only to it, chosen by ``rng`` among those that do; None when none does. With chance
    ``perceivable`` (0..1) the choice is among the phrases that say a colour or a position, where one
    picks ``obj`` out: what a robot whose backbone tells colours and places apart better than 58
    categories can check in the image."""
    name = label(obj["category"])
    color = (
        ""
        if obj["color"] == obj["category"] or len(CATEGORIES[obj["category"]].colors) == 1
        else obj["color"]
    )
    options = [name, f"{obj['size']} {name}"]
    if color:
        options += [f"{color} {name}", f"{color} one"]
    for phrase in POSITION_PHRASES.values():
        options += [f"{name} {phrase}", f"one {phrase}"]
        if color:
            options.append(f"{color} {name} {phrase}")
    for other in graph["objects"]:  # landmarks of other categories named by their noun alone
        if other["category"] != obj["category"] and [o["id"] for o in _by_noun(other, graph)] == [
            other["id"]
        ]:
            options += [f"{name} {RELATION_WORDS[r]} the {label(other['category'])}" for r in RELATION_WORDS]
    unique = [d for d in options if _picks_out(d, obj, graph)]
    if not unique:
        return None
    if perceivable and rng.random() < perceivable:
        seen = [d for d in unique if _perceivable(d)]
        unique = seen or unique
    short = [d for d in unique if " " not in d]  # prefer the plain noun a little when it suffices
    return rng.choice(short if short and rng.random() < 0.3 else unique)


def _perceivable(desc: str) -> bool:
    """Whether a description says a colour or a position word (and no landmark)."""
    mention = parse_mention(desc)
    return bool(mention.colors or mention.position) and mention.landmark is None


def _by_noun(obj: dict, graph: dict) -> list[dict]:
    return resolve(Mention((obj["category"],)), graph)


def _picks_out(desc: str, obj: dict, graph: dict) -> bool:
    """Whether ``desc`` resolves to ``obj`` alone, a position word or a landmark only where it sets
    ``obj`` apart from others that fit the rest of ``desc`` (no "the plate on the left" for the only
    plate) and only where it is true of ``obj``."""
    mention = parse_mention(desc)
    if [o["id"] for o in resolve(mention, graph)] != [obj["id"]]:
        return False
    if mention.position is None and mention.landmark is None:
        return True
    rest = resolve(mention.head(), graph)
    if mention.position is not None and mention.landmark is not None:
        return False  # one narrowing at a time keeps descriptions natural
    if mention.position is not None:
        return len(rest) >= 2
    rels = {(r["subject"], r["relation"], r["object"]) for r in graph.get("relations", [])}
    landmark = resolve(mention.landmark, graph)
    return (
        len(rest) >= 2 and len(landmark) == 1 and _related(rest, mention.relation, landmark[0], rels) == [obj]
    )


def answer_kind(answer: str) -> str:
    """'yes', 'no' or 'which' (the user asks back) for an answer of :class:`SimUser`; 'unknown' else."""
    text = answer.lower().strip()
    if "which one" in text or text.startswith(("which", "sorry, which", "i don't see")):
        return "which"
    if text.startswith(NO_OPENERS) and not text.startswith(("nothing", "now")):
        return "no"
    if text.startswith(YES_OPENERS):
        return "yes"
    return "unknown"


@dataclass(frozen=True)
class Reply:
    """The user's answer to one question: the text, whether the question was about the target (None:
    it could not tell which object) and whether the text names the target."""

    text: str
    about_target: bool | None
    names_target: bool


@dataclass
class SimUserConfig:
    """How the simulated user talks."""

    hint_prob: float = 0.4  # chance that a "no" goes on to name the target ("no, the kiwi is better for me")


_YES = ["yes please", "yes, that's the one", "yes, the {d} please", "yep, that one", "exactly, the {d}",
        "sure, that would be great", "yes, thank you", "yeah, I'd like the {d}", "that's it"]  # fmt: skip
_NO_HINT = ["no, the {d} seems better for me", "not that one, I'd rather have the {d}",
            "no, I want the {d}", "no thanks, could you get the {d} instead?", "no, the {d} please",
            "nope, I meant the {d}"]  # fmt: skip
_NO = ["no", "no thanks", "not that one", "nope", "no, something else", "no, not really"]
_WHICH = ["which one do you mean?", "sorry, which one do you mean?", "hmm, which one?"]
_WHICH_MANY = ["there's more than one {d}, which one do you mean?", "which {d} do you mean?"]
_WHICH_NONE = [
    "I don't see that here, which one do you mean?",
    "sorry, which one do you mean? I don't see it",
]


class SimUser:
    """A simulated user who wants ``target_obj`` (an object id or the graph's object dict) in the scene
    of ``scene_graph`` and answers questions about it truthfully; ``rng`` (a random.Random or a seed)
    varies the wording."""

    def __init__(self, target_obj: int | dict, scene_graph: dict, rng: random.Random | int | None = None,
                 config: SimUserConfig | None = None):  # fmt: skip
        target_id = target_obj["id"] if isinstance(target_obj, dict) else int(target_obj)
        by_id = {o["id"]: o for o in scene_graph["objects"]}
        if target_id not in by_id:
            raise KeyError(
                f"SimUser: target object {target_id} is not in the scene graph (ids {sorted(by_id)})"
            )
        self.target, self.graph = by_id[target_id], scene_graph
        self.rng = rng if isinstance(rng, random.Random) else random.Random(rng)
        self.config = config or SimUserConfig()

    def is_about_target(self, question: str) -> bool | None:
        """True if ``question`` is about the target, False if it is about another object (or objects
        that are all not the target), None if the user cannot tell which object it means."""
        mention = parse_mention(question)
        if mention.empty:
            return None
        ids = {o["id"] for o in resolve(mention, self.graph)}
        if not ids:
            return None
        if self.target["id"] not in ids:
            return False
        return True if len(ids) == 1 else None

    def reply(self, question: str) -> Reply:
        """The answer to ``question`` with what it means (see :class:`Reply`)."""
        rng, about = self.rng, self.is_about_target(question)
        desc = describe(self.target, self.graph, rng)
        if about is True:
            template = rng.choice(_YES)
            return Reply(template.format(d=desc or label(self.target["category"])), True, "{d}" in template)
        if about is False:
            if desc is not None and rng.random() < self.config.hint_prob:
                return Reply(rng.choice(_NO_HINT).format(d=desc), False, True)
            return Reply(rng.choice(_NO), False, False)
        mention = parse_mention(question)
        matches = resolve(mention, self.graph) if not mention.empty else []
        cats = {o["category"] for o in matches}
        if not mention.empty and not matches:
            return Reply(rng.choice(_WHICH_NONE), None, False)
        if len(cats) == 1 and len(matches) > 1:
            return Reply(rng.choice(_WHICH_MANY).format(d=label(cats.pop())), None, False)
        return Reply(rng.choice(_WHICH), None, False)

    def answer(self, question: str) -> str:
        """A truthful free-form answer to ``question``."""
        return self.reply(question).text


_ASK = ["Do you want the {d}?", "How about the {d}?", "Should I get the {d}?", "Is it the {d}?",
        "Do you need the {d}?", "Would you like the {d}?", "Shall I bring you the {d}?",
        "Are you looking for the {d}?", "Can I get you the {d}?", "Do you mean the {d}?"]  # fmt: skip


class SimQuestioner:
    """The simulated human questioner of IM-Dial-sim: asks about one candidate region at a time with a
    description that picks out that object in ``graph``; ``verb`` ("drink from") adds intention-specific
    questions ("Do you want to drink from the red can?"). ``perceivable`` is :func:`describe`'s;
    with chance ``vague`` (0..1) a question names its object by the bare noun even where that does not
    pick it out, or (half of those) by a category of ``vocabulary`` (default: every category; the
    train split's seen ones keep held-out nouns out of training) that the scene does not hold, as a
    learned questioner does (the user then asks back)."""

    def __init__(self, graph: dict, rng: random.Random, verb: str | None = None,
                 perceivable: float = 0.0, vague: float = 0.0,
                 vocabulary: Iterable[str] | None = None):  # fmt: skip
        self.graph, self.rng, self.verb = graph, rng, verb
        self.perceivable, self.vague = perceivable, vague
        self.vocabulary = sorted(CATEGORIES if vocabulary is None else vocabulary)
        self.by_id = {o["id"]: o for o in graph["objects"]}

    def ask(self, remaining: list[int]) -> tuple[str, int]:
        """(question, id of the object asked about) for one of the ``remaining`` candidate ids."""
        order = list(remaining)
        self.rng.shuffle(order)
        if self.vague and self.rng.random() < self.vague:  # the bare noun, or one the scene lacks
            present = {o["category"] for o in self.graph["objects"]}
            absent = [c for c in self.vocabulary if c not in present]
            if absent and self.rng.random() < 0.5:
                return self._question(label(self.rng.choice(absent))), order[0]
            return self._question(label(self.by_id[order[0]]["category"])), order[0]
        for obj_id in order:
            desc = describe(self.by_id[obj_id], self.graph, self.rng, self.perceivable)
            if desc is not None:
                return self._question(desc), obj_id
        obj_id = order[0]  # nothing picks it out: ask with the bare noun, the user will ask back
        return self._question(label(self.by_id[obj_id]["category"])), obj_id

    def _question(self, desc: str) -> str:
        templates = _ASK + ([f"Do you want to {self.verb} the {{d}}?"] * 2 if self.verb else [])
        return self.rng.choice(templates).format(d=desc)
