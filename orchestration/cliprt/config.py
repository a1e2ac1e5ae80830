"""The CLIP-RT study's config tree and its variants (see cliprt_ablation.py): the component configs
as its nodes, a preset and ``key=value`` overrides, and ``tasks``/``image_size`` fanned out to the
stages that use them."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from ela.models.cliprt.bc import BCTrainConfig
from ela.models.cliprt.model import CLIPRTConfig, check_config
from ela.orchestration.job import JobConfig, load_job_config
from ela.platform.checks import at_least, non_empty
from ela.platform.config import ConfigError
from ela.sim.tasks import TASKS
from ela.sim.world.scene_spec import OBSERVATION_CAMERAS
from ela.workers.cliprt.collect import CollectConfig
from ela.workers.cliprt.evaluator import EvalConfig
from ela.workers.cliprt.learner import LearnerConfig, check_learner_config
from ela.workers.cliprt.pretrain_data import PretrainDataConfig
from ela.workers.cliprt.std import StdRunConfig


@dataclass(frozen=True)
class Variant:
    kind: str  # "cliprt" (match language actions), "bc" (classifier head) or "random" (the reference policy)
    action_text: str = "language"  # "opaque" for CLIP-RT-Action
    finetune: bool = True  # False: evaluate the pretrained model as is (CLIP-RT-Zero)
    std: bool = True  # finetune on STD data too (False: CLIP-RT-Passive)
    # the context's fusion (CLIPRTConfig.fusion): "add" is eq. 5.3; "film" the deviation that lets the
    # instruction change what the image votes for, finetuned from the same eq. 5.3 pretraining
    fusion: str = "add"

    @property
    def learned(self) -> bool:
        """A learned policy, started from a pretraining stage (not the random reference baseline)."""
        return self.kind != "random"

    @property
    def pretrain_stage(self) -> str:
        """The pretraining stage this variant starts from: the one with its own action text."""
        return PRETRAIN_STAGES[self.action_text]


PRETRAIN_STAGES = {"language": "pretrain", "opaque": "pretrain_action"}  # action_text -> its stage


VARIANTS = {
    "cliprt": Variant("cliprt"),
    "cliprt_action": Variant("cliprt", action_text="opaque"),
    "cliprt_passive": Variant("cliprt", std=False),
    "cliprt_zero": Variant("cliprt", finetune=False),
    "bc": Variant("bc"),
    "cliprt_film": Variant("cliprt", fusion="film"),  # a deviation from the paper (docs/cliprt.md)
    # the reference baseline of the closed-loop trials: uniform draws among the vocabulary's actions
    "random": Variant("random", finetune=False, std=False),
}
LABELS = {
    "cliprt": "CLIP-RT",
    "cliprt_action": "CLIP-RT-Action",
    "cliprt_passive": "CLIP-RT-Passive",
    "cliprt_zero": "CLIP-RT-Zero",
    "bc": "BC",
    "cliprt_film": "CLIP-RT-FiLM",
    "random": "Random",
}  # each variant's name in tables and findings


@dataclass
class CliprtAblationConfig(JobConfig):
    experiment: str = "cliprt"  # MLflow experiment
    # collected and evaluated (sets collect/eval), names in TASKS
    tasks: list[str] = non_empty(factory=lambda: list(TASKS))
    variants: list[str] = non_empty(factory=lambda: list(VARIANTS))  # in VARIANTS
    # px of every observation (sets collect, std, pretrain and eval image sizes)
    image_size: int = at_least(1, default=128)
    # the camera of every observation (sets collect, std, pretrain and eval cameras): a name in
    # sim/world/scene_spec.py's OBSERVATION_CAMERAS ("front", "top", "side", "wrist")
    camera: str = "front"
    dataset: str = ""  # an existing dataset index (workers/cliprt/collect.py layout) instead of collecting
    collect: CollectConfig = field(default_factory=CollectConfig)  # teleoperated demonstrations
    std: StdRunConfig = field(default_factory=StdRunConfig)  # the STD fleet
    pretrain: PretrainDataConfig = field(default_factory=PretrainDataConfig)  # broad data
    pretrain_actors: int = at_least(1, default=2)  # actors writing the broad data
    # the CLIP-RT model: its backbone (model.clip.pretrained=ela-sim is the CLIP of model.clip.name
    # pretrained on the sim's pairs, built once, cached; ela-conv in the default preset) and action text
    model: CLIPRTConfig = field(default_factory=CLIPRTConfig)
    actions: str = ""  # actions file the policies learn and store; "" = sim/cliprt/data/actions.yaml
    pretrain_learner: LearnerConfig = field(default_factory=LearnerConfig)  # pretraining on broad data
    learner: LearnerConfig = field(default_factory=LearnerConfig)  # finetuning (init_checkpoint: per variant)
    bc: BCTrainConfig = field(default_factory=BCTrainConfig)  # the BC head's training loop
    eval: EvalConfig = field(default_factory=EvalConfig)  # closed-loop trials (tasks follow `tasks`)
    # trainings of every variant (pretraining included) with seeds seed, seed + 1, ...: each one is
    # checked offline and run on the same held-out steps and trials, and the findings pool them
    seeds: int = at_least(1, default=1)


TRAIN_KEYS = ("epochs", "batch_size", "lr", "warmup_steps", "weight_decay")  # the loop's, in run params


def variant_params(name: str, cfg: CliprtAblationConfig, k: int = 0) -> dict[str, Any]:
    """The MLflow params of variant ``name``'s run (training seed index ``k``): what sets it apart from
    the others. Its name and label, its :class:`Variant` fields, ``language_supervision`` (its actions
    as words, not opaque ids), the pretraining stage it starts from, its training seed, and when it
    is finetuned the loop that does it (``train.loop``: learner or bc, with ``train.epochs``, ...)."""
    spec = VARIANTS[name]
    out: dict[str, Any] = {"variant": name, "label": LABELS[name], **asdict(spec)}
    out["language_supervision"] = spec.learned and spec.action_text == "language"
    out["pretrain_stage"] = spec.pretrain_stage if spec.learned else "none"
    if spec.learned and spec.finetune:
        loop = cfg.bc if spec.kind == "bc" else cfg.learner
        out["train.loop"] = "bc" if spec.kind == "bc" else "learner"
        out |= {f"train.{key}": getattr(loop, key) for key in TRAIN_KEYS if hasattr(loop, key)}
        out["seed"] = loop.seed + k
    else:
        out["train.loop"] = "none"
        out["seed"] = cfg.seed + k  # the policy's (random draws) or the evaluation's seed
    return out


def pretrain_params(action_text: str, cfg: CliprtAblationConfig, k: int = 0) -> dict[str, Any]:
    """The MLflow params of the pretraining run with ``action_text`` supervision (seed index ``k``)."""
    loop = cfg.pretrain_learner
    return {"action_text": action_text, "language_supervision": action_text == "language",
            **{f"train.{key}": getattr(loop, key) for key in TRAIN_KEYS}, "seed": loop.seed + k}  # fmt: skip


def resolve(cfg: CliprtAblationConfig) -> CliprtAblationConfig:
    """Check names and push ``tasks``, ``image_size`` and ``camera`` into the sub-configs."""
    for key, kind, known in (("tasks", "task", sorted(TASKS)), ("variants", "variant", list(VARIANTS))):
        for i, name in enumerate(getattr(cfg, key)):
            if name not in known:
                raise ConfigError(f"{key}.{i}: unknown {kind} {name!r}; known: {', '.join(known)}",
                                  f"{key}.{i}", name, f"one of {', '.join(known)}")  # fmt: skip
    if cfg.camera not in OBSERVATION_CAMERAS:
        known = ", ".join(OBSERVATION_CAMERAS)
        raise ConfigError(f"camera: unknown camera {cfg.camera!r}; known: {known}", "camera", cfg.camera,
                          f"one of {known}")  # fmt: skip
    check_config(cfg.model)  # action text and fusion, before any stage runs
    for learner in (cfg.learner, cfg.pretrain_learner):
        check_learner_config(learner)
    size, camera = cfg.image_size, cfg.camera
    return replace(
        cfg,
        collect=replace(cfg.collect, tasks=list(cfg.tasks), image_size=size, camera=camera),
        std=replace(cfg.std, image_size=size, camera=camera),
        pretrain=replace(cfg.pretrain, image_size=size, camera=camera),
        eval=replace(cfg.eval, tasks=list(cfg.tasks), image_size=size, camera=camera),
        learner=replace(cfg.learner, seed=cfg.seed),
        pretrain_learner=replace(cfg.pretrain_learner, seed=cfg.seed),
        bc=replace(cfg.bc, seed=cfg.seed),
    )


def parse(argv: list[str]) -> CliprtAblationConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides, resolved."""
    return resolve(load_job_config(CliprtAblationConfig, "cliprt", argv))
