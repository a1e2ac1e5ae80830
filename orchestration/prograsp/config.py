"""The PROGrasp job's config tree: the component configs as its nodes, a preset and ``key=value``
overrides, and the checks no type can make."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ela.models.clip.model import ClipConfig
from ela.models.prograsp.pragmatic import PragmaticConfig
from ela.orchestration.job import JobConfig, load_job_config
from ela.platform.config import ConfigError
from ela.sim.prograsp.grasping import GraspConfig
from ela.workers.prograsp.evaluator import EvalConfig
from ela.workers.prograsp.online_actors import OnlineEvalConfig
from ela.workers.prograsp.train import ModuleTrainConfig, ProposalConfig

EVAL_SPLITS = ("val", "test-seen", "test-unseen", "test-cluttered")  # the splits Table 4.1 reports
SIZE_KEYS = {"val": "val", "test-seen": "test_seen", "test-unseen": "test_unseen",
             "test-cluttered": "test_cluttered"}  # split -> its key under sizes  # fmt: skip


@dataclass
class IMDialSimSizes:
    """Records per IM-Dial-sim split (the paper's IM-Dial: 400 / 100 / 100 / 100 / 100)."""

    train: int = 400  # records with dialogs the modules learn from
    val: int = 100  # records with dialogs (GDH and the Fig. 4.5 sweep run here)
    test_seen: int = 100  # test-seen: no dialogs, seen categories
    test_unseen: int = 100  # test-unseen: the target is of a held-out category
    test_cluttered: int = 100  # test-cluttered: more objects, packed and stacked

    def as_splits(self) -> dict[str, int]:
        return {"train": self.train, "val": self.val, "test-seen": self.test_seen,
                "test-unseen": self.test_unseen, "test-cluttered": self.test_cluttered}  # fmt: skip


@dataclass
class PrograspEvalConfig(JobConfig):
    experiment: str = "prograsp"  # MLflow experiment
    sizes: IMDialSimSizes = field(default_factory=IMDialSimSizes)  # records per split
    image_size: int = 128  # px, square IM-Dial-sim images
    data_dir: str = ""  # an IM-Dial-sim directory made earlier (split JSON, images, scenes) to use instead
    # the backbone of the crop and text features: pretrained=ela-sim is the tiny CLIP pretrained on the
    # sim's pairs (built once, cached); else an open_clip tag, a file, or "" for a seeded random init
    clip: ClipConfig = field(default_factory=ClipConfig)
    features: ProposalConfig = field(default_factory=ProposalConfig)  # how proposals are cut and encoded
    train: ModuleTrainConfig = field(default_factory=ModuleTrainConfig)  # VG, Q-gen, A-int training
    pragmatic: PragmaticConfig = field(default_factory=PragmaticConfig)  # Algorithm 1: T and λ (0.9 best)
    eval: EvalConfig = field(default_factory=EvalConfig)  # the modules at test time (rounds: pragmatic's T)
    sweep_lams: list[float] = field(default_factory=lambda: [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0])  # Fig. 4.5
    online: OnlineEvalConfig = field(default_factory=OnlineEvalConfig)  # Table 4.5's episodes
    grasp: GraspConfig = field(default_factory=GraspConfig)  # how the online episodes grasp a box
    actors: int = 2  # evaluation actors (offline and online)
    shard_size: int = 20  # records per evaluation shard
    # trainings of the three modules, seeds seed, seed + 1, ...: each is evaluated offline and online
    # on the same records and scenes, and the findings pool them (the data and CLIP are shared)
    seeds: int = 1


def parse(argv: list[str]) -> PrograspEvalConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides, checked."""
    return check(load_job_config(PrograspEvalConfig, "prograsp", argv))


def check(cfg: PrograspEvalConfig) -> PrograspEvalConfig:
    """``cfg`` with T (``pragmatic.rounds``) and the job's seed in the components that use them, if the
    values that no type says are sound; else a ConfigError naming the key."""
    sizes = cfg.sizes.as_splits()
    if cfg.online.episodes < 0:
        raise ConfigError(f"online.episodes: expected 0 or more, got {cfg.online.episodes}",
                          "online.episodes", cfg.online.episodes, "an int >= 0")  # fmt: skip
    if cfg.online.episodes > sizes["test-seen"] and not cfg.data_dir:
        raise ConfigError(
            f"online.episodes={cfg.online.episodes}: the online scenes come from test-seen, which has "
            f"sizes.test_seen={sizes['test-seen']} records",
            "online.episodes", cfg.online.episodes, f"at most sizes.test_seen ({sizes['test-seen']})",
        )  # fmt: skip
    if not 0.0 <= cfg.online.non_ambiguous <= 1.0:
        value = cfg.online.non_ambiguous
        raise ConfigError(f"online.non_ambiguous: expected a fraction in [0, 1], got {value}",
                          "online.non_ambiguous", value, "a float in [0, 1]")  # fmt: skip
    if not 0.0 <= cfg.pragmatic.lam <= 1.0:
        raise ConfigError(f"pragmatic.lam: expected λ in [0, 1], got {cfg.pragmatic.lam}",
                          "pragmatic.lam", cfg.pragmatic.lam, "a float in [0, 1]")  # fmt: skip
    if cfg.seeds < 1:
        raise ConfigError(f"seeds: expected 1 or more trainings, got {cfg.seeds}", "seeds", cfg.seeds,
                          "an int >= 1")  # fmt: skip
    T = cfg.pragmatic.rounds
    if T < 1:
        raise ConfigError(f"pragmatic.rounds: expected T >= 1, got {T}", "pragmatic.rounds", T, "an int >= 1")
    if cfg.eval.rounds not in (T, EvalConfig().rounds):  # set by hand: T has one key
        raise ConfigError(f"eval.rounds={cfg.eval.rounds}: T is pragmatic.rounds (now {T}); set that instead",
                          "eval.rounds", cfg.eval.rounds, f"pragmatic.rounds={cfg.eval.rounds}")  # fmt: skip
    seed = cfg.seed
    pragmatic = replace(cfg.pragmatic, seed=seed)
    return replace(cfg, pragmatic=pragmatic, eval=replace(cfg.eval, rounds=T, seed=seed),
                   train=replace(cfg.train, seed=seed))  # fmt: skip
