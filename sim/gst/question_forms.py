"""The forms of SimDial's questions, without the scene: which kind of question a sentence is, if it is
one the simulated questioner could have asked (sim/gst/simdial.py), else None.

GST's generator uses this to re-ask malformed questions ("what is to it?", a colour where an object
name belongs) on SimDial: the language of the embedded world is the questioner's, so a sentence
outside it is one no answerer, simulated or learned, has seen. It reads no scene graph, so it says
nothing about whether the question is true or answerable from the image.
"""

from __future__ import annotations

import re
from functools import lru_cache

from ela.sim.gst.simdial import label, plural
from ela.sim.world.objects import COLORS

RELATIONS = r"(?:left of|right of|behind|in front of)"
# kind → forms; {obj} a category's label, {objs} its plural, {color} a colour of the world
FORMS: dict[str, tuple[str, ...]] = {
    "exist": ("is there a {obj}", "do you see a {obj}", "can you see any {obj}"),
    "count": (
        "how many objects are there",
        "how many things are on the table",
        "how many {objs} are there",
        "how many {objs} can you see",
    ),  # fmt: skip
    "color": ("what color is the {obj}", "what colour is the {obj}", "which color is the {obj}"),
    "category": ("what is the {color} object", "what is the {color} thing"),
    "size": ("is the {obj} big or small", "how big is the {obj}", "what size is the {obj}"),
    "left": ("what is to the left of the {obj}",),
    "right": ("what is to the right of the {obj}",),
    "relation": ("is the {obj} " + RELATIONS + " the {obj}",),
    "table": ("what color is the table", "what does the table look like"),
    "light": ("how is the lighting", "is the room bright", "is it bright or dim"),
    "it_color": ("what color is it", "and its colour"),
    "it_size": ("is it big", "how big is it"),
    "it_near": (
        "what is left of it",
        "what is to the right of it",
        "what is behind it",
        "what is in front of it",
    ),
}


@lru_cache(maxsize=8)
def _patterns(categories: tuple[str, ...]) -> list[tuple[str, re.Pattern]]:
    alt = lambda words: "(?:" + "|".join(re.escape(w) for w in sorted(words, key=len, reverse=True)) + ")"  # noqa: E731
    slots = {"obj": alt(label(c) for c in categories), "objs": alt(plural(c) for c in categories),
             "color": alt(COLORS)}  # fmt: skip
    out = []
    for kind, forms in FORMS.items():
        for form in forms:
            body = re.sub(r"\{(\w+)\}", lambda m: slots[m[1]], form)
            out.append((kind, re.compile(body + r" ?\?")))
    return out


def question_kind(question: str, categories: tuple[str, ...]) -> str | None:
    """The kind (a key of ``FORMS``) of ``question`` if it is one of SimDial's question forms with a
    known category or colour in each slot, else None."""
    q = " ".join(question.lower().split())
    for kind, pattern in _patterns(tuple(categories)):
        if pattern.fullmatch(q):
            return kind
    return None
