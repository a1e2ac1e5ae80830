"""IM-Dial-sim: the embedded stand-in for IM-Dial (PROGrasp §4.4.1), generated from rendered scenes.

Each record is a tabletop scene with two or more objects that satisfy an intention-oriented
instruction ("I am thirsty." -> a bottle and a red can) among distractors, the candidate boxes (2-D
boxes from the scene graph), the target (one candidate, chosen by the seed) and, in train and val, a
dialog between the simulated questioner and the simulated user (sim/prograsp/sim_user.py) with region labels
R_0..R_N (eq. 4.2): R_0 = every candidate, then fewer as the answers rule candidates out, down to the
target. Test splits carry no rounds. test-unseen targets a held-out category that no other split
contains; test-cluttered packs more objects tighter and stacks some on flat ones, so they occlude
each other. A draw whose candidates are out of view or hidden is drawn again.

``out_dir`` gets ``<split>.json`` (the IM-Dial layout of platform/imdial.py), ``images/<split>/<id>.png``
(paths in the records are relative to the split file) and ``<split>.scenes.jsonl``: per record the
intention, the object ids of target and candidates, the resolved scene spec (to rebuild the scene for
grasping) and the scene graph (for the simulated user: ``SimUser(meta["target_id"], meta["graph"])``).
One build, one graph (N + 1 segmentation renders, for boxes and visible fractions) and one RGB render
per scene; ``render_images=False`` skips the RGB render and the PNG.

``python -m ela.sim.prograsp.imdial_sim --out DIR [--sizes train=400,...]`` generates it from the shell.
"""

from __future__ import annotations

import json
import math
import os
import random
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ela.platform.imdial import SPLITS, IMDialRecord, QARound, write_split
from ela.sim.prograsp.intentions import Intention, IntentionTable, load_intentions
from ela.sim.prograsp.sim_user import SimQuestioner, SimUser, SimUserConfig
from ela.sim.world.objects import CATEGORIES, get_category
from ela.sim.world.scene import TABLE_AREA, ObjectSpec, SceneSpec, build_scene

PAPER_SIZES = {"train": 400, "val": 100, "test-seen": 100, "test-unseen": 100, "test-cluttered": 100}
DIALOG_SPLITS = ("train", "val")  # the splits with question/answer rounds
SIZES = ("small", "medium", "large")  # size classes of objects outside test-cluttered
STACK_BASES = ("book", "notebook", "plate", "box", "tissue_box", "keyboard")  # flat tops to stack on


@dataclass
class IMDialSimConfig:
    """How IM-Dial-sim scenes and dialogs are drawn; the defaults make the paper's split sizes."""

    sizes: dict[str, int] = field(default_factory=lambda: dict(PAPER_SIZES))  # records per split
    image_size: int = 128  # px, square images
    render_images: bool = True  # render RGB and write PNGs (False: graphs and boxes only, faster)
    with_arm: bool = False  # build the arm into the scene (it stays out of the front camera's view)
    n_candidates: tuple[int, int] = (2, 4)  # objects that satisfy the instruction, inclusive range
    n_distractors: tuple[int, int] = (1, 3)  # objects that do not, inclusive range
    cluttered_objects: tuple[int, int] = (7, 9)  # all objects of a test-cluttered scene, inclusive
    # m, (x range, y range) of the object centres in test-cluttered
    cluttered_area: tuple[tuple[float, float], tuple[float, float]] = ((0.40, 0.67), (-0.2, 0.2))
    cluttered_sizes: tuple[str, ...] = ("small", "medium")  # size classes in test-cluttered (they must fit)
    cluttered_stack_prob: float = 0.4  # chance that a test-cluttered object goes on a flat one's top
    cluttered_gap: float = 0.004  # m between object footprints in test-cluttered (0.01 elsewhere)
    min_visible: float = 0.5  # visible fraction every candidate needs (0..1)
    min_visible_cluttered: float = 0.1  # ... in test-cluttered, where occlusion is the point
    max_rounds: int = 3  # T, question/answer rounds at most per dialog
    max_tries: int = 30  # scene draws per record before giving up
    user: SimUserConfig = field(default_factory=SimUserConfig)  # how the simulated user talks


def generate_imdial_sim(
    out_dir: str | os.PathLike,
    sizes: dict[str, int] | None = None,
    seed: int = 0,
    image_size: int | None = None,
    render_images: bool | None = None,
    config: IMDialSimConfig | None = None,
    table: IntentionTable | None = None,
) -> dict[str, Path]:
    """Generate IM-Dial-sim into ``out_dir``: ``sizes`` records per split (a split left out is not
    written), ``image_size`` px square images, PNGs unless ``render_images`` is False (each None:
    the value of ``config``, default IMDialSimConfig()); ``table`` the intention table (default
    sim/prograsp/data/intentions.yaml). The same seed gives the same files. Returns {split: its JSON file}."""
    cfg = config or IMDialSimConfig()
    cfg = replace(
        cfg,
        image_size=cfg.image_size if image_size is None else int(image_size),
        render_images=cfg.render_images if render_images is None else bool(render_images),
    )
    sizes = dict(cfg.sizes if sizes is None else sizes)
    for split in sizes:
        if split not in SPLITS:
            raise ValueError(
                f"generate_imdial_sim: sizes has unknown split {split!r}; expected {', '.join(SPLITS)}"
            )
    table = table or load_intentions()
    out = Path(out_dir)
    paths = {}
    for split, n in sizes.items():
        samples = [make_sample(split, i, seed, cfg, table, out) for i in range(int(n))]
        paths[split] = write_split(out / f"{split}.json", split, [r for r, _ in samples])
        _write_jsonl(out / f"{split}.scenes.jsonl", [m for _, m in samples])
    return paths


def make_sample(
    split: str, index: int, seed: int, cfg: IMDialSimConfig, table: IntentionTable, out: Path
) -> tuple[IMDialRecord, dict]:
    """Record ``index`` of ``split`` and its scene metadata (see the module docstring); writes its PNG
    under ``out`` when ``cfg.render_images``."""
    rid = f"{split}-{index:05d}"
    intention, spec, graph, cand_idx, target_idx, rgb = _draw_scene(split, index, seed, cfg, table)
    image = f"images/{split}/{rid}.png"  # named even when not rendered: where the PNG goes
    if rgb is not None:
        _write_png(out / image, rgb)
    lang = random.Random(f"{seed}:{split}:{index}")
    instruction = lang.choice(intention.phrasings)
    boxes = {o["id"]: tuple(float(v) for v in o["box"]) for o in graph["objects"] if o["box"]}
    rounds, labels = [], [[boxes[i] for i in cand_idx]]
    if split in DIALOG_SPLITS:
        rounds, labels = simulate_dialog(
            graph, cand_idx, target_idx, lang, intention.verb, cfg.max_rounds, cfg.user
        )
    record = IMDialRecord(
        rid, image, instruction, [boxes[i] for i in cand_idx], boxes[target_idx], rounds, labels
    )
    meta = {"id": rid, "intention": intention.id, "instruction": instruction, "target_id": target_idx,
            "candidate_ids": cand_idx, "spec": asdict(spec), "graph": graph}  # fmt: skip
    return record, meta


def _draw_scene(
    split: str, index: int, seed: int, cfg: IMDialSimConfig, table: IntentionTable
) -> tuple[Intention, SceneSpec, dict, list[int], int, np.ndarray | None]:
    """(intention, resolved spec, graph, candidate ids, target id, RGB [H, W, 3] uint8 or None unless
    ``cfg.render_images``) of the first draw whose candidates are all in view and visible enough."""
    need = cfg.min_visible_cluttered if split == "test-cluttered" else cfg.min_visible
    for attempt in range(cfg.max_tries):
        rng = np.random.default_rng([seed, SPLITS.index(split), index, attempt])
        intention = _pick(table.for_split(split == "test-unseen"), rng)
        try:
            objects, cand_idx, target_idx = _sample_objects(intention, split, table, cfg, rng)
            spec = SceneSpec(objects=objects, seed=int(rng.integers(2**31 - 1)))
            scene = build_scene(spec, with_arm=cfg.with_arm, image_size=cfg.image_size)
        except ValueError:  # the objects did not fit the table
            continue
        try:
            graph = scene.graph()
            if all(graph["objects"][i]["box"] and graph["objects"][i]["visible"] >= need for i in cand_idx):
                rgb = scene.render()[0] if cfg.render_images else None
                return intention, scene.spec, graph, cand_idx, target_idx, rgb
        finally:
            scene.close()
    raise RuntimeError(
        f"IM-Dial-sim {split} record {index}: no scene in {cfg.max_tries} draws kept every candidate visible"
    )


def simulate_dialog(
    graph: dict,
    candidate_ids: list[int],
    target_id: int,
    rng: random.Random,
    verb: str | None = None,
    max_rounds: int = 3,
    user_config: SimUserConfig | None = None,
) -> tuple[list[QARound], list[list[tuple]]]:
    """A dialog of at most ``max_rounds`` rounds: the questioner asks about a remaining candidate, the
    user answers; returns (rounds, region labels R_0..R_N as lists of boxes). A candidate leaves the set
    when the user says no to it; the set becomes the target alone once an answer confirms or names it."""
    box = {o["id"]: tuple(float(v) for v in o["box"]) for o in graph["objects"] if o["box"]}
    questioner = SimQuestioner(graph, rng, verb)
    user = SimUser(target_id, graph, rng, user_config)
    remaining = list(candidate_ids)
    rounds, labels = [], [[box[i] for i in remaining]]
    for _ in range(max_rounds):
        if remaining == [target_id]:
            break
        question, asked = questioner.ask(remaining)
        reply = user.reply(question)
        if reply.about_target or reply.names_target:
            remaining = [target_id]
        elif reply.about_target is False:
            remaining = [i for i in remaining if i != asked]
        rounds.append(QARound(question, reply.text, box[asked]))
        labels.append([box[i] for i in remaining])
    return rounds, labels


def _pick(items: list, rng: np.random.Generator):
    return items[int(rng.integers(len(items)))]


def _sample_objects(
    intention: Intention, split: str, table: IntentionTable, cfg: IMDialSimConfig, rng: np.random.Generator
) -> tuple[list[ObjectSpec], list[int], int]:
    """(objects, candidate indices, target index): candidates of the intention's categories with
    distinct (category, colour), distractors of other categories, shuffled."""
    unseen = split == "test-unseen"
    allowed = sorted(CATEGORIES) if unseen else table.seen_categories()
    cats = [c for c in intention.categories if c in allowed]
    n_cand = int(rng.integers(cfg.n_candidates[0], cfg.n_candidates[1] + 1))
    first = _pick(sorted(c for c in cats if c in table.held_out), rng) if unseen else None
    sizes = cfg.cluttered_sizes if split == "test-cluttered" else SIZES
    cands = _draw_candidates(cats, n_cand, first, sizes, rng)
    if len(cands) < 2:
        raise ValueError(f"intention {intention.id!r}: fewer than 2 distinct candidates in {split}")
    pool = [c for c in allowed if c not in intention.categories]
    if split == "test-cluttered":
        lo, hi = cfg.cluttered_objects
        n_dis = max(int(rng.integers(lo, hi + 1)) - len(cands), 1)
    else:
        n_dis = int(rng.integers(cfg.n_distractors[0], cfg.n_distractors[1] + 1))
    picks = rng.choice(len(pool), size=min(n_dis, len(pool)), replace=False)
    distractors = [ObjectSpec(pool[i], size=str(rng.choice(sizes))) for i in picks]
    objects = cands + distractors
    order = [int(i) for i in rng.permutation(len(objects))]
    objects = [objects[i] for i in order]
    cand_idx = sorted(order.index(k) for k in range(len(cands)))
    target = order.index(0) if unseen else _pick(cand_idx, rng)
    if split == "test-cluttered":
        objects = _pack(objects, cfg, rng)
    return objects, cand_idx, target


def _draw_candidates(
    cats: list[str], n: int, first: str | None, sizes: tuple[str, ...], rng: np.random.Generator
) -> list[ObjectSpec]:
    """``n`` candidate objects (``first``'s category first when given), no two of the same category
    and colour, so that a description can always tell them apart."""
    taken: set[tuple[str, str]] = set()
    out = []
    for k in range(n):
        options = [
            (c, col) for c in ([first] if k == 0 and first else cats) for col in CATEGORIES[c].colors
            if (c, col) not in taken
        ]  # fmt: skip
        if not options:
            break
        fresh = [o for o in options if o[0] not in {t[0] for t in taken}]
        cat, color = _pick(fresh if fresh and rng.random() < 0.7 else options, rng)
        taken.add((cat, color))
        out.append(ObjectSpec(cat, color=color, size=str(rng.choice(sizes))))
    return out


def _pack(
    objects: list[ObjectSpec], cfg: IMDialSimConfig, rng: np.random.Generator, tries: int = 300
) -> list[ObjectSpec]:
    """Objects with (x, y) m and yaw deg packed close together: centres in ``cfg.cluttered_area``,
    footprints (the axis-aligned bounds of each rotated rectangle) on the table and
    ``cfg.cluttered_gap`` m apart, some small ones stacked on a flat object listed before them
    (build_scene puts an object on the one already at its place); ValueError when one finds no place."""
    (tx0, tx1), (ty0, ty1) = TABLE_AREA
    rects: dict[int, tuple[float, float, float, float]] = {}  # index -> footprint on the table, m
    out: list[ObjectSpec | None] = [None] * len(objects)
    area = [float(np.prod(np.subtract(*get_category(o.category).extents(o.size)[::-1])[:2])) for o in objects]
    bases = [k for k, o in enumerate(objects) if o.category in STACK_BASES]
    used_bases: set[int] = set()  # one object on each base
    for k in sorted(range(len(objects)), key=lambda k: -area[k]):  # the big ones first
        o = objects[k]
        yaw = float(rng.choice([0.0, 90.0]) + rng.normal(0.0, 5.0))
        cx0, cy0, cx1, cy1 = _bounds(o, yaw, cfg.cluttered_gap)
        if rng.random() < cfg.cluttered_stack_prob:
            for b in bases:
                p = out[b].pos if b < k and b in rects and b not in used_bases else None
                if p is not None and _inside((p[0] + cx0, p[1] + cy0, p[0] + cx1, p[1] + cy1), rects[b]):
                    out[k] = ObjectSpec(o.category, o.color, o.size, p, yaw)
                    used_bases.add(b)
                    break
            if out[k] is not None:
                continue
        for _ in range(tries):
            p = (float(rng.uniform(*cfg.cluttered_area[0])), float(rng.uniform(*cfg.cluttered_area[1])))
            r = (p[0] + cx0, p[1] + cy0, p[0] + cx1, p[1] + cy1)
            on_table = tx0 <= r[0] and r[2] <= tx1 and ty0 <= r[1] and r[3] <= ty1
            if on_table and not any(
                r[0] < q[2] and q[0] < r[2] and r[1] < q[3] and q[1] < r[3] for q in rects.values()
            ):
                rects[k] = r
                out[k] = ObjectSpec(o.category, o.color, o.size, p, yaw)
                break
        else:
            raise ValueError(f"{o.category} ({o.size}): no free place left in {cfg.cluttered_area} m")
    return out


def _inside(r: tuple, q: tuple) -> bool:
    """Whether rectangle r (x0, y0, x1, y1) lies within rectangle q."""
    return q[0] <= r[0] and r[2] <= q[2] and q[1] <= r[1] and r[3] <= q[3]


def _bounds(o: ObjectSpec, yaw: float, gap: float) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) m of the object's footprint about its origin at ``yaw`` deg, grown by gap / 2."""
    lo, hi = get_category(o.category).extents(o.size)
    a = math.radians(yaw)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    turned = corners @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    (x0, y0), (x1, y1) = turned.min(axis=0) - gap / 2, turned.max(axis=0) + gap / 2
    return float(x0), float(y0), float(x1), float(y1)


def scene_spec_from_json(raw: dict) -> SceneSpec:
    """The resolved SceneSpec of a ``<split>.scenes.jsonl`` entry's "spec", to rebuild the scene."""
    objects = [
        ObjectSpec(o["category"], o["color"], o["size"], tuple(o["pos"]), o["yaw"]) for o in raw["objects"]
    ]
    return SceneSpec(
        objects=objects,
        fixtures=list(raw["fixtures"]),
        table=dict(raw["table"]),
        lighting=raw["lighting"],
        seed=int(raw["seed"]),
        camera_jitter=bool(raw["camera_jitter"]),
    )


def read_scenes(split_path: str | os.PathLike) -> dict[str, dict]:
    """The scene metadata beside a split file (``<split>.scenes.jsonl``), by record id."""
    path = Path(split_path)
    meta = path.with_name(path.name.removesuffix(".json") + ".scenes.jsonl")
    try:
        lines = meta.read_text().splitlines()
    except FileNotFoundError:
        raise FileNotFoundError(f"{meta}: no scene metadata beside {path}") from None
    out = {}
    for n, line in enumerate(lines):
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{meta}: line {n + 1} is not valid JSON: {err}") from None
        out[entry["id"]] = entry
    return out


def _write_png(path: Path, rgb: np.ndarray) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    Image.fromarray(rgb).save(tmp, format="PNG")
    os.replace(tmp, path)


def _write_jsonl(path: Path, entries: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        for e in entries:
            f.write(json.dumps(e) + "\n")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    """``python -m ela.sim.prograsp.imdial_sim --out DIR [--seed 0] [--image-size 128] [--no-images]
    [--sizes train=400,val=100,...]``: generate IM-Dial-sim into DIR."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m ela.sim.prograsp.imdial_sim", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", required=True, help="directory for the split files and images")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice")
    parser.add_argument("--image-size", type=int, default=128, help="px, square images")
    parser.add_argument("--no-images", action="store_true", help="graphs and boxes only, no PNGs")
    parser.add_argument("--sizes", default="", help="split=N,... (default: the paper's 400/100/100/100/100)")
    args = parser.parse_args(argv)
    sizes = dict(PAPER_SIZES)
    for item in filter(None, args.sizes.split(",")):
        split, sep, n = item.partition("=")
        if not sep or not n.strip().isdigit():
            parser.error(f"--sizes: expected split=N, got {item!r}")
        sizes[split.strip()] = int(n)
    paths = generate_imdial_sim(args.out, sizes, args.seed, args.image_size, not args.no_images)
    for split, path in paths.items():
        print(f"{split}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
