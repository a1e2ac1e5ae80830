"""The PROGrasp job's config tree: the component configs as its nodes, a preset and ``key=value``
overrides, and the checks no type can make."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from ela.models.clip.model import ClipConfig
from ela.models.prograsp.pragmatic import PragmaticConfig
from ela.orchestration.job import JobConfig, load_job_config
from ela.platform.checks import at_least, non_empty, probability
from ela.platform.config import ConfigError
from ela.sim.prograsp.grasping import GraspConfig
from ela.workers.prograsp.evaluator import EvalConfig
from ela.workers.prograsp.features import ProposalConfig
from ela.workers.prograsp.online_actors import OnlineEvalConfig
from ela.workers.prograsp.train import ModuleTrainConfig

EVAL_SPLITS = ("val", "test-seen", "test-unseen", "test-cluttered")  # the splits Table 4.1 reports
SIZE_KEYS = {"val": "val", "test-seen": "test_seen", "test-unseen": "test_unseen",
             "test-cluttered": "test_cluttered"}  # split -> its key under sizes  # fmt: skip


# each module's own switches in ModuleTrainConfig, logged on its MLflow run beside the shared ones
MODULE_KEYS = {"vg": ("vg_epochs", "vg_rounds", "vg_hidden", "vg_match", "aint_holdout", "practice"),
               "qgen": ("dialog_epochs", "qgen_questions", "d_model", "practice"),
               "aint": ("dialog_epochs", "aint_discriminative", "aint_epochs", "aint_holdout", "aint_belief",
                        "vg_hidden", "counterfactual", "aint_match", "d_model", "practice")}  # fmt: skip


def module_params(module: str, cfg: ModuleTrainConfig) -> dict[str, Any]:
    """The MLflow params of ``module``'s training run (vg, qgen, aint): its name, its epochs and switches
    (:data:`MODULE_KEYS`), and the optimizer's settings and seed, which the modules share."""
    own = {key: getattr(cfg, key) for key in MODULE_KEYS[module]}
    practice = own.pop("practice")
    own.update({f"practice_{k}": v for k, v in asdict(practice).items()})
    epochs = own.pop("vg_epochs" if module == "vg" else "dialog_epochs")
    if module == "aint" and cfg.aint_discriminative:
        epochs = own.pop("aint_epochs")
    return {"module": module, "epochs": epochs, **own, "batch_size": cfg.batch_size, "lr": cfg.lr,
            "weight_decay": cfg.weight_decay, "seed": cfg.seed}  # fmt: skip


@dataclass
class IMDialSimSizes:
    """Records per IM-Dial-sim split (the paper's IM-Dial: 400 / 100 / 100 / 100 / 100)."""

    train: int = at_least(1, default=400)  # records with dialogs the modules learn from
    val: int = at_least(0, default=100)  # records with dialogs (GDH, the Fig. 4.5 sweep; 0: not evaluated)
    test_seen: int = at_least(0, default=100)  # test-seen: no dialogs, seen categories (0: not evaluated)
    test_unseen: int = at_least(0, default=100)  # test-unseen: held-out target category (0: not evaluated)
    test_cluttered: int = at_least(0, default=100)  # test-cluttered: more objects, packed (0: not evaluated)

    def as_splits(self) -> dict[str, int]:
        return {"train": self.train, "val": self.val, "test-seen": self.test_seen,
                "test-unseen": self.test_unseen, "test-cluttered": self.test_cluttered}  # fmt: skip


@dataclass
class PrograspEvalConfig(JobConfig):
    experiment: str = "prograsp"  # MLflow experiment
    sizes: IMDialSimSizes = field(default_factory=IMDialSimSizes)  # records per split
    image_size: int = at_least(1, default=128)  # px, square IM-Dial-sim images
    data_dir: str = ""  # an IM-Dial-sim directory made earlier (split JSON, images, scenes) to use instead
    # the backbone of the crop and text features: pretrained=ela-sim is the tiny CLIP pretrained on the
    # sim's pairs (built once, cached); else an open_clip tag, a file, or "" for a seeded random init
    clip: ClipConfig = field(default_factory=ClipConfig)
    features: ProposalConfig = field(default_factory=ProposalConfig)  # how proposals are cut and encoded
    train: ModuleTrainConfig = field(default_factory=ModuleTrainConfig)  # VG, Q-gen, A-int training
    pragmatic: PragmaticConfig = field(default_factory=PragmaticConfig)  # Algorithm 1: T and λ (0.9 best)
    eval: EvalConfig = field(default_factory=EvalConfig)  # the modules at test time (rounds: pragmatic's T)
    # Fig. 4.5
    sweep_lams: list[float] = non_empty(probability(), factory=lambda: [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0])
    online: OnlineEvalConfig = field(default_factory=OnlineEvalConfig)  # Table 4.5's episodes
    grasp: GraspConfig = field(default_factory=GraspConfig)  # how the online episodes grasp a box
    actors: int = at_least(1, default=2)  # evaluation actors (offline and online)
    shard_size: int = at_least(1, default=20)  # records per evaluation shard
    # trainings of the three modules, seeds seed, seed + 1, ...: each is evaluated offline and online
    # on the same records and scenes, and the findings pool them (the data and CLIP are shared)
    seeds: int = at_least(1, default=1)


def parse(argv: list[str]) -> PrograspEvalConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides, checked."""
    return check(load_job_config(PrograspEvalConfig, "prograsp", argv))


def check(cfg: PrograspEvalConfig) -> PrograspEvalConfig:
    """``cfg`` with T (``pragmatic.rounds``) and the job's seed in the components that use them, if the
    values that no field's range can say (one bounding another) are sound; else a ConfigError naming
    the key."""
    sizes = cfg.sizes.as_splits()  # every value is in its field's range already (load_config)
    if cfg.online.episodes > sizes["test-seen"] and not cfg.data_dir:
        raise ConfigError(
            f"online.episodes={cfg.online.episodes}: the online scenes come from test-seen, which has "
            f"sizes.test_seen={sizes['test-seen']} records",
            "online.episodes", cfg.online.episodes, f"at most sizes.test_seen ({sizes['test-seen']})",
        )  # fmt: skip
    T = cfg.pragmatic.rounds
    if cfg.eval.rounds not in (T, EvalConfig().rounds):  # set by hand: T has one key
        raise ConfigError(f"eval.rounds={cfg.eval.rounds}: T is pragmatic.rounds (now {T}); set that instead",
                          "eval.rounds", cfg.eval.rounds, f"pragmatic.rounds={cfg.eval.rounds}")  # fmt: skip
    seed = cfg.seed
    pragmatic = replace(cfg.pragmatic, seed=seed)
    train = replace(cfg.train, seed=seed, practice=replace(cfg.train.practice, rounds=T))
    return replace(cfg, pragmatic=pragmatic, eval=replace(cfg.eval, rounds=T, seed=seed),
                   train=train)  # fmt: skip
