"""The CLIP-RT study's config tree and its variants (see cliprt_ablation.py): the component configs
as its nodes, a preset and ``key=value`` overrides, and ``tasks``/``image_size`` fanned out to the
stages that use them."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ela.models.cliprt.bc import BCTrainConfig
from ela.models.cliprt.model import CLIPRTConfig
from ela.orchestration.job import JobConfig, load_job_config
from ela.platform.config import ConfigError
from ela.sim.tasks import TASKS
from ela.workers.cliprt.collect import CollectConfig
from ela.workers.cliprt.evaluator import EvalConfig
from ela.workers.cliprt.learner import LearnerConfig
from ela.workers.cliprt.pretrain_data import PretrainDataConfig
from ela.workers.cliprt.std import StdRunConfig


@dataclass(frozen=True)
class Variant:
    kind: str  # "cliprt" (match language actions), "bc" (classifier head) or "random" (the reference policy)
    action_text: str = "language"  # "opaque" for CLIP-RT-Action
    finetune: bool = True  # False: evaluate the pretrained model as is (CLIP-RT-Zero)
    std: bool = True  # finetune on STD data too (False: CLIP-RT-Passive)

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
    # the reference baseline of the closed-loop trials: uniform draws among the vocabulary's actions
    "random": Variant("random", finetune=False, std=False),
}
LABELS = {
    "cliprt": "CLIP-RT",
    "cliprt_action": "CLIP-RT-Action",
    "cliprt_passive": "CLIP-RT-Passive",
    "cliprt_zero": "CLIP-RT-Zero",
    "bc": "BC",
    "random": "Random",
}  # each variant's name in tables and findings


@dataclass
class CliprtAblationConfig(JobConfig):
    experiment: str = "cliprt"  # MLflow experiment
    tasks: list[str] = field(
        default_factory=lambda: list(TASKS)
    )  # collected and evaluated (sets collect/eval)
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))  # names in VARIANTS
    image_size: int = 128  # px of every observation (sets collect, std, pretrain and eval image sizes)
    dataset: str = ""  # an existing dataset index (workers/cliprt/collect.py layout) instead of collecting
    collect: CollectConfig = field(default_factory=CollectConfig)  # teleoperated demonstrations
    std: StdRunConfig = field(default_factory=StdRunConfig)  # the STD fleet
    pretrain: PretrainDataConfig = field(default_factory=PretrainDataConfig)  # broad data
    pretrain_actors: int = 2  # actors writing the broad data
    # the CLIP-RT model: its backbone (model.clip.pretrained=ela-sim is the tiny CLIP pretrained on the
    # sim's pairs, built once, cached) and its action text
    model: CLIPRTConfig = field(default_factory=CLIPRTConfig)
    actions: str = ""  # actions file the policies learn and store; "" = sim/cliprt/data/actions.yaml
    pretrain_learner: LearnerConfig = field(default_factory=LearnerConfig)  # pretraining on broad data
    learner: LearnerConfig = field(default_factory=LearnerConfig)  # finetuning (init_checkpoint: per variant)
    bc: BCTrainConfig = field(default_factory=BCTrainConfig)  # the BC head's training loop
    eval: EvalConfig = field(default_factory=EvalConfig)  # closed-loop trials (tasks follow `tasks`)
    # trainings of every variant (pretraining included) with seeds seed, seed + 1, ...: each one is
    # checked offline and run on the same held-out steps and trials, and the findings pool them
    seeds: int = 1


def resolve(cfg: CliprtAblationConfig) -> CliprtAblationConfig:
    """Check names and push ``tasks`` and ``image_size`` into the sub-configs."""
    for name in cfg.tasks:
        if name not in TASKS:
            raise ValueError(f"tasks: unknown task {name!r}; known tasks: {sorted(TASKS)}")
    for name in cfg.variants:
        if name not in VARIANTS:
            raise ValueError(f"variants: unknown variant {name!r}; known: {list(VARIANTS)}")
    if cfg.seeds < 1:
        raise ConfigError(f"seeds: expected 1 or more trainings, got {cfg.seeds}", "seeds", cfg.seeds,
                          "an int >= 1")  # fmt: skip
    size = cfg.image_size
    return replace(
        cfg,
        collect=replace(cfg.collect, tasks=list(cfg.tasks), image_size=size),
        std=replace(cfg.std, image_size=size),
        pretrain=replace(cfg.pretrain, image_size=size),
        eval=replace(cfg.eval, tasks=list(cfg.tasks), image_size=size),
        learner=replace(cfg.learner, seed=cfg.seed),
        pretrain_learner=replace(cfg.pretrain_learner, seed=cfg.seed),
        bc=replace(cfg.bc, seed=cfg.seed),
    )


def parse(argv: list[str]) -> CliprtAblationConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides, resolved."""
    return resolve(load_job_config(CliprtAblationConfig, "cliprt", argv))
