"""Captions from a scene graph, in varied phrasing: objects, colours, counts, relations and the gripper.

The graph is ``Scene.graph()`` (sim/world/scene.py): ``objects`` with ``id``, ``name``, ``category``,
``color``, ``size``, ``box`` ([x1, y1, x2, y2] px or None) and ``visible``; ``relations`` as
``{"subject", "relation", "object"}`` over object ids; ``table`` with ``color`` / ``texture``; and,
where the arm was posed for pretraining, ``gripper`` (``arm_pose.gripper_facts``: ``open``,
``nearest`` object id and ``dir``, where that object lies from the gripper).
Pure Python, no torch: CLIP pretraining pairs a rendered image with one of these strings.
"""

from __future__ import annotations

import random
from collections import Counter

NUMBER_WORDS = ["no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten"]
SCENE_TEMPLATES = ("list", "left_to_right", "count", "relation", "colours", "where", "gripper")
# dir (where the object lies from the gripper) -> "<object> ... the gripper" / "the gripper ... <object>"
OBJECT_FROM_GRIPPER = {"left": "left of", "right": "right of", "front": "in front of", "behind": "behind"}
GRIPPER_FROM_OBJECT = {
    "left": "to the right of",
    "right": "to the left of",
    "front": "behind",
    "behind": "in front of",
}
GRIPPER_PHRASINGS = (
    "the gripper is {state}, {g_rel} {the_o}",
    "{the_o} is {o_rel} the gripper",
    "the {state} gripper is {g_rel} {the_o}",
    "{a_o} {o_rel} {a_state} gripper",
    "{objects} and {a_state} gripper",
)
# relation -> its kind: the relation template draws a kind first ("on" and others are their own kind)
RELATION_KIND = {"left of": "side", "right of": "side", "behind": "depth", "in front of": "depth"}
CROP_TEMPLATES = ("{ao}", "a photo of {ao}", "{ao} on a table", "a close-up of {ao}", "{o}")


def noun(obj: dict) -> str:
    """The object's category as words (``"coffee_mug"`` -> ``"coffee mug"``)."""
    return str(obj.get("category") or obj.get("name") or "object").replace("_", " ").replace("-", " ")


def colour_word(obj: dict) -> str:
    """The object's colour name, or "" when the graph gives none (or only an RGB triple)."""
    color = obj.get("color")
    return color.replace("_", " ") if isinstance(color, str) else ""


def describe(obj: dict, with_colour: bool = True, with_size: bool = False) -> str:
    """``"small red mug"``-style phrase without an article."""
    words = []
    if with_size and isinstance(obj.get("size"), str):
        words.append(obj["size"])
    if with_colour and colour_word(obj):
        words.append(colour_word(obj))
    words.append(noun(obj))
    return " ".join(words)


def plural(word: str) -> str:
    """English plural of the last word of ``word`` ("box" -> "boxes", "cup" -> "cups")."""
    head, _, last = word.rpartition(" ")
    if last.endswith(("s", "x", "z", "ch", "sh")):
        last += "es"
    elif last.endswith("y") and last[-2:-1] not in "aeiou":
        last = last[:-1] + "ies"
    else:
        last += "s"
    return f"{head} {last}".strip()


def article(phrase: str) -> str:
    """``"an apple"`` / ``"a mug"``."""
    return ("an " if phrase[:1] in "aeiou" else "a ") + phrase


def join_and(items: list[str]) -> str:
    """``["a", "b", "c"]`` -> ``"a, b and c"``."""
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


MIN_VISIBLE = 0.4  # fraction of an object's pixels that must show for a caption to name it


def visible_objects(graph: dict, min_visible: float = MIN_VISIBLE) -> list[dict]:
    """Objects at least ``min_visible`` in view (``visible`` is 0..1 or a bool), ordered left to right
    in the image (box centre x; world y, left = +y, when there is no box)."""
    objects = [o for o in graph.get("objects", []) if float(o.get("visible", 1.0)) >= min_visible]

    def x_key(obj: dict) -> float:
        box = obj.get("box")
        return (box[0] + box[2]) / 2.0 if box else float(obj.get("position", [0.0, 0.0])[1]) * -1000.0

    return sorted(objects, key=x_key)


def _count_phrase(objects: list[dict]) -> str:
    counts = Counter(noun(o) for o in objects)
    parts = [
        f"{NUMBER_WORDS[min(n, 10)]} {plural(name) if n > 1 else name}" for name, n in sorted(counts.items())
    ]
    return join_and(parts)


def _table_phrase(graph: dict) -> str:
    table = graph.get("table") or {}
    words = [w for w in (table.get("color"), table.get("texture")) if isinstance(w, str)]
    return "the " + " ".join([*words, "table"]) if words else "the table"


def _relation_phrase(graph: dict, rng: random.Random) -> tuple[str, set]:
    """One relation between visible objects and the ids it names; its kind (left/right, behind/in
    front, on) drawn first, so that depth relations are as common as side ones."""
    by_id = {o.get("id"): o for o in visible_objects(graph)}
    relations = [r for r in graph.get("relations", []) if r["subject"] in by_id and r["object"] in by_id]
    if not relations:
        return "", set()
    kinds: dict[str, list[dict]] = {}
    for r in relations:
        kinds.setdefault(RELATION_KIND.get(r["relation"], r["relation"]), []).append(r)
    rel = rng.choice(kinds[rng.choice(sorted(kinds))])
    subject, obj = describe(by_id[rel["subject"]]), describe(by_id[rel["object"]])
    phrase = f"{article(subject)} {str(rel['relation']).replace('_', ' ')} {article(obj)}"
    return phrase, {rel["subject"], rel["object"]}


def _gripper_near(graph: dict) -> tuple[dict, str] | None:
    """(the visible object nearest the gripper, where it lies from the gripper), or None when the
    graph has no gripper entry or its nearest object is not visible."""
    gripper = graph.get("gripper") or {}
    near = next((o for o in visible_objects(graph) if o.get("id") == gripper.get("nearest")), None)
    where = gripper.get("dir")
    return (near, where) if near is not None and where in OBJECT_FROM_GRIPPER else None


def _gripper_phrase(graph: dict, rng: random.Random, phrases: list[str]) -> str:
    """A caption of where the gripper is from its nearest visible object and whether it is open
    (``GRIPPER_PHRASINGS``); "" when ``_gripper_near`` finds none."""
    found = _gripper_near(graph)
    if found is None:
        return ""
    near, where = found
    state = "open" if graph["gripper"].get("open") else "closed"
    obj = describe(near, with_size=rng.random() < 0.2)
    return rng.choice(GRIPPER_PHRASINGS).format(
        state=state,
        a_state=article(state),
        the_o="the " + obj,
        a_o=article(obj),
        g_rel=GRIPPER_FROM_OBJECT[where],
        o_rel=OBJECT_FROM_GRIPPER[where],
        objects=", ".join(rng.sample(phrases, len(phrases))),
    )


def canonical_caption(graph: dict) -> str:
    """The one deterministic caption of a scene: its objects from left to right, with colours."""
    objects = visible_objects(graph)
    if not objects:
        return f"an empty {_table_phrase(graph)[4:]}"
    return "from left to right: " + join_and([article(describe(o)) for o in objects])


def scene_caption(graph: dict, rng: random.Random, template: str | None = None) -> str:
    """One caption of the scene in a phrasing drawn by ``rng`` (or the named ``template``)."""
    objects = visible_objects(graph)
    if not objects:
        return canonical_caption(graph)
    if template is None:  # the gripper template only where the graph can say where the gripper is
        usable = [t for t in SCENE_TEMPLATES if t != "gripper" or _gripper_near(graph)]
        template = rng.choice(usable)
    if template not in SCENE_TEMPLATES:
        raise ValueError(f"caption template {template!r} unknown; known: {SCENE_TEMPLATES}")
    phrases = [article(describe(o, with_size=rng.random() < 0.2)) for o in objects]
    if template == "list":
        shuffled = rng.sample(phrases, len(phrases))
        return f"{join_and(shuffled)} on {_table_phrase(graph)}"
    if template == "left_to_right":
        return canonical_caption(graph)
    if template == "count":
        n = NUMBER_WORDS[min(len(objects), 10)]
        return f"{n} object{'s' if len(objects) > 1 else ''} on the table: {_count_phrase(objects)}"
    if template == "relation":
        relation, named = _relation_phrase(graph, rng)
        others = [p for p, o in zip(phrases, objects, strict=True) if o.get("id") not in named]
        return relation + (f", with {join_and(others)}" if relation and others else "") or join_and(phrases)
    if template == "gripper":
        return _gripper_phrase(graph, rng, phrases) or canonical_caption(graph)
    if template == "colours":
        colours = sorted({colour_word(o) for o in objects if colour_word(o)})
        return f"{join_and(colours) or 'plain'} things on the table: {_count_phrase(objects)}"
    left, right = objects[0], objects[-1]
    if left is right:
        return f"{article(describe(left))} alone on {_table_phrase(graph)}"
    return f"{article(describe(left))} on the left and {article(describe(right))} on the right"


def scene_captions(graph: dict, n: int, seed: int) -> list[str]:
    """``n`` captions of one scene, phrasings drawn with ``seed``."""
    rng = random.Random(seed)
    return [scene_caption(graph, rng) for _ in range(n)]


def object_caption(obj: dict, rng: random.Random) -> str:
    """A caption for a crop of one object (``"a photo of a red mug"``)."""
    phrase = describe(obj, with_colour=rng.random() < 0.8)
    return rng.choice(CROP_TEMPLATES).format(o=phrase, ao=article(phrase))


def category_prompt(category: str) -> str:
    """The zero-shot prompt of a category name."""
    return "a photo of " + article(category.replace("_", " "))
