"""``ela grasp``: one interactive PROGrasp episode, a person answering the robot's questions.

    ela grasp --instruction "I am thirsty." --modules CHECKPOINT_DIR [--seed 0] [--T 3] [--lam 0.9]

Draws an IM-Dial-sim scene for the instruction's intention (sim/prograsp/data/intentions.yaml; an instruction
the table does not know gets a scene of a seeded intention) or takes one with ``--scenes SPLIT.json
--record ID``; the robot asks T questions at the prompt (answers are read with ``input()``, so stdin
may be a pipe), saves the frame with the chosen box as ``frame.png`` in ``--out`` (default
``<ELA_HOME>/grasp/seed-<seed>/``), grasps the box in MuJoCo and reports what it lifted (``after.png``).

``--modules`` is where VG, Q-gen and A-int come from: a directory with the trained checkpoints
``clip.pt``, ``vg.pt``, ``qgen.pt`` and ``aint.pt``, or ``package.module:function`` /
``file.py:function``, a function ``(image [H, W, 3] uint8, boxes px) -> (vg, qgen, aint)`` with the
contracts of models/prograsp/pragmatic.py (see ``ela.workers.prograsp.online.load_module_factory``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from ela.platform.home import local_home


def configure(parser: argparse.ArgumentParser) -> None:
    """The command line of ``ela grasp``."""
    parser.add_argument("--instruction", required=True, help='what the person says, e.g. "I am thirsty."')
    parser.add_argument(
        "--modules",
        required=True,
        help="checkpoint folder (clip.pt, vg.pt, qgen.pt, aint.pt) or module:function",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene and of the asked candidates")
    parser.add_argument("--T", type=int, default=3, help="rounds of questions")
    parser.add_argument("--lam", type=float, default=0.9, help="λ of pragmatic inference (0 = LiteralGrasp)")
    parser.add_argument("--method", default="prograsp", choices=("silent", "literal", "prograsp"))
    parser.add_argument("--scenes", default=None, help="an IM-Dial-sim split file to take the scene from")
    parser.add_argument("--record", default=None, help="record id in --scenes")
    parser.add_argument("--image-size", type=int, default=128, help="px, square camera image")
    parser.add_argument("--out", default=None, help="folder for frame.png, after.png and episode.json")


def _normal(text: str) -> str:
    return re.sub(r"[^a-z' ]", "", text.lower()).strip()


def scene_for_instruction(instruction: str, seed: int, image_size: int = 128) -> tuple[dict, str]:
    """(IM-Dial-sim scene entry for the instruction, the intention id used): the intention whose
    phrasings contain the instruction, else one drawn by ``seed``."""
    from ela.sim.prograsp.imdial_sim import IMDialSimConfig, make_sample
    from ela.sim.prograsp.intentions import IntentionTable, load_intentions

    table = load_intentions()
    seen = table.for_split(False)
    match = [it for it in seen if _normal(instruction) in {_normal(p) for p in it.phrasings}]
    intention = match[0] if match else seen[np.random.default_rng(seed).integers(len(seen))]
    only = IntentionTable((intention,), table.held_out, table.path)
    cfg = IMDialSimConfig(image_size=image_size, render_images=False)
    _, meta = make_sample("test-seen", 0, seed, cfg, only, Path("."))  # no PNG: nothing is written
    return {**meta, "instruction": instruction}, intention.id


def _scene_from_file(path: str, record: str | None, instruction: str) -> dict:
    from ela.sim.prograsp.imdial_sim import read_scenes

    scenes = read_scenes(path)
    if record not in scenes:
        raise SystemExit(f"ela grasp: --record {record!r} is not in {path}; it has {sorted(scenes)[:5]}...")
    return {**scenes[record], "instruction": instruction}


def _person(question: str) -> str:
    print(f"robot: {question}", flush=True)
    try:
        answer = input("you: ").strip()
    except EOFError:  # stdin ran out: an empty answer
        answer = ""
    if not sys.stdin.isatty():  # a piped answer is not echoed by a terminal: show it in the transcript
        print(answer, flush=True)
    return answer


def _save_png(path: Path, rgb: np.ndarray, box=None, label: str = "") -> None:
    from PIL import Image, ImageDraw

    image = Image.fromarray(rgb)
    if box is not None:
        draw = ImageDraw.Draw(image)
        draw.rectangle([float(v) for v in box], outline=(255, 40, 40), width=2)
        if label:
            draw.text((float(box[0]), max(0.0, float(box[1]) - 11)), label, fill=(255, 40, 40))
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path, format="PNG")


def run(args: argparse.Namespace) -> int:
    """One interactive episode; prints the dialog, the chosen box and the grasp's outcome; 0 when an
    object was lifted, 1 when not."""
    from ela.sim.prograsp.grasping import grasp_box
    from ela.workers.prograsp.online import OnlineConfig, build_episode_scene, choose_box, load_module_factory

    # the modules load before anything renders: open_clip's triton and Mesa's llvmpipe (EGL) each
    # bring an LLVM, and loading triton's second crashes the process
    factory = load_module_factory(args.modules)
    if args.scenes:
        meta = _scene_from_file(args.scenes, args.record, args.instruction)
        print(f"scene: {meta['id']} of {args.scenes}")
    else:
        meta, intention = scene_for_instruction(args.instruction, args.seed, args.image_size)
        print(f"scene: seed {args.seed}, drawn for the intention {intention!r}")
    out = Path(args.out) if args.out else local_home() / "grasp" / f"seed-{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    cfg = OnlineConfig(image_size=args.image_size)
    scene, arm = build_episode_scene(meta, cfg)
    try:
        rgb, _ = scene.render(cfg.camera)
        graph = scene.graph(cfg.camera)
        boxes = [tuple(float(v) for v in o["box"]) for o in graph["objects"] if o["box"]]
        print("objects: " + ", ".join(o["name"] for o in graph["objects"] if o["box"]))
        vg, qgen, aint = factory(rgb, boxes)
        print(f"you: {args.instruction}")
        rng = np.random.default_rng(args.seed)
        box, dialog, _ = choose_box(
            args.method, args.instruction, vg, qgen, aint, _person, args.T, args.lam, rng
        )
        chosen = _object_at(graph, box)
        _save_png(out / "frame.png", rgb, box, chosen or "")
        print(
            f"chosen box: {[round(v, 1) for v in box]} ({chosen or 'no object'}); frame: {out / 'frame.png'}"
        )
        result = grasp_box(scene, arm, box, cfg.camera)
        lifted = (
            graph["objects"][result.lifted_object_id]["name"] if result.lifted_object_id is not None else None
        )
        _save_png(out / "after.png", scene.render(cfg.camera)[0])
    finally:
        scene.close()
    report = {"instruction": args.instruction, "dialog": dialog, "chosen_box": list(box), "chosen": chosen,
              "lifted": lifted, "success": result.success, "target_xyz": result.target_xyz,
              "reasons": result.reasons}  # fmt: skip
    (out / "episode.json").write_text(json.dumps(report, indent=2))
    print(f"grasp: lifted the {lifted}" if lifted else f"grasp: nothing lifted ({'; '.join(result.reasons)})")
    return 0 if result.success else 1


def _object_at(graph: dict, box) -> str | None:
    """The name of the object whose box overlaps ``box`` most (IoU > 0.5), or None."""
    from ela.workers.prograsp.online import box_iou

    best = max((o for o in graph["objects"] if o["box"]), key=lambda o: box_iou(o["box"], box), default=None)
    return best["name"] if best is not None and box_iou(best["box"], box) > 0.5 else None
