"""PROGrasp's online experiment (§4.5, Table 4.5): one episode from instruction to a lifted object.

An episode rebuilds an IM-Dial-sim scene with the arm, lets a method pick a box, and grasps it:

    SilentGrasp      VG alone on the instruction (no question)
    LiteralGrasp     Algorithm 1's dialog with λ = 0 (VG reads the dialog, A-int is ignored)
    PROGrasp         Algorithm 1's dialog with λ (0.9 in the paper)
    Random proposal  the reference baseline: a seeded random object box of the scene (no module)

The user is the simulated user of sim/prograsp/sim_user.py (or any ``answer_fn``, e.g. a person at a prompt).
Object discovery: the chosen box has IoU > 0.5 with the target's box. Grasp success: the target
object is lifted and held (sim/prograsp/grasping.py). The modules are the callables of
models/prograsp/pragmatic.py's
contracts (``vg.propose / vg.log_prob``, ``qgen(history, box)``, ``aint(question, answer, boxes)``),
already bound to the scene's image; :func:`load_module_factory` builds them for an image.
"""

from __future__ import annotations

import importlib
import importlib.util
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ela.models.prograsp.pragmatic import Box, VisualGrounding, pragmatic_dialog, silent_grasp
from ela.sim.prograsp.grasping import GraspConfig, grasp_box
from ela.sim.prograsp.imdial_sim import scene_spec_from_json
from ela.sim.prograsp.sim_user import SimUser
from ela.sim.world.arm import Arm
from ela.sim.world.scene import Scene, build_scene

METHODS = ("silent", "literal", "prograsp", "random")  # SilentGrasp, LiteralGrasp (λ = 0), PROGrasp (λ),
# and the reference baseline: a random proposal
QGen = Callable[[Sequence[str], Box], str]
AInt = Callable[[str, str, Sequence[Box]], Any]
# image [H, W, 3] uint8 and candidate proposal boxes (px) -> (vg, qgen, aint) bound to that image
ModuleFactory = Callable[[np.ndarray, list[Box]], tuple[VisualGrounding, QGen, AInt]]


@dataclass
class OnlineConfig:
    """How an online episode is set up."""

    image_size: int = 128  # px, square; must be the size the scene's boxes were made at (IM-Dial-sim's)
    camera: str = "front"  # the camera the boxes and the depth image come from
    discovery_iou: float = 0.5  # IoU above which the chosen box counts as the target (object discovery)


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two boxes [x1, y1, x2, y2] (px); 0 when either is empty."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def build_episode_scene(scene_meta: dict, config: OnlineConfig | None = None) -> tuple[Scene, Arm]:
    """The scene of an IM-Dial-sim entry (``<split>.scenes.jsonl``) rebuilt with the arm at home."""
    cfg = config or OnlineConfig()
    if "spec" not in scene_meta:
        raise KeyError(
            f"scene entry {scene_meta.get('id')!r}: no 'spec' key (expected a .scenes.jsonl entry)"
        )
    scene = build_scene(scene_spec_from_json(scene_meta["spec"]), with_arm=True, image_size=cfg.image_size)
    return scene, Arm(scene.model, scene.data)


def choose_box(
    method: str,
    instruction: str,
    vg: VisualGrounding,
    qgen: QGen,
    aint: AInt,
    answer_fn: Callable[[str], str],
    T: int,
    lam: float,
    rng: np.random.Generator,
    proposals: Sequence[Box] = (),
) -> tuple[Box, list[str], int]:
    """(chosen box, dialog [ℓ, q1, a1, ...], number of questions asked) of ``method`` (one of METHODS);
    ``random`` draws one of ``proposals`` (every object box of the scene, px) with ``rng``."""
    if method == "silent":
        index, proposals = silent_grasp(vg, instruction)
        return proposals[index], [instruction], 0
    if method == "random":
        if not proposals:
            raise ValueError("method 'random': expected the scene's proposals to draw from, got none")
        return tuple(float(v) for v in proposals[int(rng.integers(len(proposals)))]), [instruction], 0
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    result = pragmatic_dialog(
        vg, qgen, answer_fn, aint, instruction, T, 0.0 if method == "literal" else lam, rng
    )
    return result.region, result.dialog, len(result.rounds)


def run_online_episode(
    scene_meta: dict,
    method: str,
    vg: VisualGrounding,
    qgen: QGen,
    aint: AInt,
    T: int = 3,
    lam: float = 0.9,
    rng: np.random.Generator | int = 0,
    answer_fn: Callable[[str], str] | None = None,
    config: OnlineConfig | None = None,
    grasp_config: GraspConfig | None = None,
    scene: tuple[Scene, Arm] | None = None,
) -> dict:
    """One online episode of Table 4.5 on an IM-Dial-sim scene entry.

    Args:
        scene_meta: a ``<split>.scenes.jsonl`` entry ("spec", "graph", "target_id", "candidate_ids",
            "instruction").
        method: "silent" | "literal" | "prograsp" | "random" (a random object box of the scene).
        vg, qgen, aint: the modules, bound to this scene's image (models/prograsp/pragmatic.py's contracts).
        T: dialog rounds; lam: λ of PROGrasp (LiteralGrasp uses 0).
        rng: a numpy Generator or a seed (the asked candidate, the simulated user's wording).
        answer_fn: who answers; None = ``SimUser(target_id, graph)``.
        scene: an already built (scene, arm) to use instead of rebuilding (e.g. the one the image came
            from); it is left as the grasp left it.

    Returns:
        {"id", "method", "instruction", "discovered" (IoU > 0.5), "iou", "grasp_success", "questions",
        "ambiguous" (>= 2 candidates), "n_candidates", "chosen_box", "target_box", "target_id",
        "lifted_object_id", "target_xyz" (m), "dialog", "grasp_reasons"}.
    """
    cfg = config or OnlineConfig()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    target_id = int(scene_meta["target_id"])
    graph = scene_meta["graph"]
    target_box = graph["objects"][target_id]["box"]
    if target_box is None:
        raise ValueError(f"scene entry {scene_meta.get('id')!r}: target object {target_id} has no box")
    if answer_fn is None:
        answer_fn = SimUser(target_id, graph, random.Random(int(rng.integers(2**31)))).answer
    instruction = scene_meta["instruction"]
    proposals = [tuple(o["box"]) for o in graph["objects"] if o.get("box")]
    box, dialog, questions = choose_box(
        method, instruction, vg, qgen, aint, answer_fn, T, lam, rng, proposals
    )
    iou = box_iou(box, target_box)
    built, arm = scene if scene is not None else build_episode_scene(scene_meta, cfg)
    try:
        grasp = grasp_box(built, arm, box, cfg.camera, target_id=target_id, config=grasp_config)
    finally:
        if scene is None:
            built.close()
    n_cand = len(scene_meta.get("candidate_ids", []))
    return {
        "id": scene_meta.get("id"),
        "method": method,
        "instruction": instruction,
        "discovered": iou > cfg.discovery_iou,
        "iou": iou,
        "grasp_success": grasp.success,
        "questions": questions,
        "ambiguous": n_cand >= 2,
        "n_candidates": n_cand,
        "chosen_box": [float(v) for v in box],
        "target_box": [float(v) for v in target_box],
        "target_id": target_id,
        "lifted_object_id": grasp.lifted_object_id,
        "target_xyz": grasp.target_xyz,
        "dialog": dialog,
        "grasp_reasons": grasp.reasons,
    }


def summarize(episodes: list[dict]) -> dict:
    """Table 4.5's figures over episodes of one method: discovery and grasp success rates (0..1) and
    mean questions, over all episodes and over the ambiguous and the non-ambiguous ones."""

    def rates(rows: list[dict]) -> dict:
        n = len(rows)
        return {
            "episodes": n,
            "discovery": sum(r["discovered"] for r in rows) / n if n else 0.0,
            "grasp_success": sum(r["grasp_success"] for r in rows) / n if n else 0.0,
            "questions": sum(r["questions"] for r in rows) / n if n else 0.0,
        }

    return {
        **rates(episodes),
        "ambiguous": rates([r for r in episodes if r["ambiguous"]]),
        "non_ambiguous": rates([r for r in episodes if not r["ambiguous"]]),
    }


def non_ambiguous_entry(scene_meta: dict, config: OnlineConfig | None = None) -> dict:
    """The scene entry with every candidate but the target taken off the table, so that one object
    satisfies the instruction (Table 4.5's non-ambiguous group). The scene is rebuilt and its graph
    (boxes, relations) recomputed; object ids shift down past the removed ones; id gets "-single"."""
    cfg = config or OnlineConfig()
    target = int(scene_meta["target_id"])
    drop = set(scene_meta["candidate_ids"]) - {target}
    spec = dict(scene_meta["spec"])
    spec["objects"] = [o for i, o in enumerate(spec["objects"]) if i not in drop]
    new_target = target - sum(i < target for i in drop)
    entry = {**scene_meta, "id": f"{scene_meta.get('id')}-single", "spec": spec,
             "target_id": new_target, "candidate_ids": [new_target]}  # fmt: skip
    scene, _ = build_episode_scene(entry, cfg)
    try:
        entry["graph"] = scene.graph(cfg.camera)
    finally:
        scene.close()
    if entry["graph"]["objects"][new_target]["box"] is None:
        raise ValueError(f"scene entry {scene_meta.get('id')!r}: the target is out of view once alone")
    return entry


def load_module_factory(spec: str) -> ModuleFactory:
    """The :data:`ModuleFactory` named by ``spec``.

    ``spec`` is ``"package.module:function"`` or ``"path/to/file.py:function"`` — a function taking
    (image [H, W, 3] uint8, proposal boxes px) and returning (vg, qgen, aint) — or a directory with
    the trained checkpoints ``clip.pt``, ``vg.pt``, ``qgen.pt`` and ``aint.pt`` (workers/prograsp/train.py's
    outputs), loaded with :class:`ela.workers.prograsp.evaluator.PrograspModules`.
    """
    if Path(spec).is_dir():
        return _checkpoint_factory(Path(spec))
    target, sep, name = spec.rpartition(":")
    if not sep or not target or not name:
        raise ValueError(
            f"--modules {spec!r}: expected a checkpoint directory, 'package.module:function' "
            "or 'file.py:function'"
        )
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise FileNotFoundError(f"--modules {spec!r}: no file {path}")
        mod_spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(mod_spec)
        mod_spec.loader.exec_module(module)
    else:
        module = importlib.import_module(target)
    factory = getattr(module, name, None)
    if not callable(factory):
        raise ValueError(f"--modules {spec!r}: {target} has no callable {name!r}")
    return factory


def _checkpoint_factory(folder: Path) -> ModuleFactory:
    """The trained VG / Q-gen / A-int of ``folder`` as a factory that encodes each new image's crops."""
    from ela.workers.prograsp.evaluator import EvalConfig, PrograspModules

    paths = {k: folder / f"{k}.pt" for k in ("clip", "vg", "qgen", "aint")}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"--modules {folder}: missing checkpoints {missing}")
    modules = PrograspModules(*(str(paths[k]) for k in ("clip", "vg", "qgen", "aint")), EvalConfig())
    return module_factory(modules)


def module_factory(modules, features=None, seed: int = 0) -> ModuleFactory:
    """A :data:`ModuleFactory` over loaded :class:`~ela.workers.prograsp.evaluator.PrograspModules`:
    each image's proposals are encoded by ``workers/prograsp/features.proposal_features`` (the features
    the modules trained on, ``features`` a ProposalConfig or None for the defaults); ``seed`` seeds
    Q-gen's sampling."""
    from ela.workers.prograsp.features import proposal_features

    def factory(image: np.ndarray, boxes: list[Box]):
        return bind_modules(modules, proposal_features(modules.clip, image, boxes, features), seed)

    return factory


def bind_modules(modules, feat: dict, seed: int = 0) -> tuple[VisualGrounding, QGen, AInt]:
    """(vg, qgen, aint) of loaded modules bound to one image's proposal features (fresh Q-gen state)."""
    import torch

    generator = torch.Generator().manual_seed(seed)
    return modules.grounding(feat), modules.question_fn(feat, generator), modules.answer_fn(feat)
