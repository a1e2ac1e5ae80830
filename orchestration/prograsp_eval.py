"""PROGrasp (chapter 4, §4.5): train VG, Q-gen and A-int on IM-Dial-sim, evaluate target discovery
against the simulated user offline and grasp online in the sim.

    ray job submit --address "$(ela cluster address)" --working-dir . \\
        --runtime-env-json "$(ela cluster runtime-env)" -- \\
        python orchestration/prograsp_eval.py [key=value ...]

Stages: IM-Dial-sim (one Ray task per split) → CLIP → proposal features (one task per split) → the
three modules (three tasks at once) → evaluation actors over shards of every split's records →
Table 4.1 (Acc@0.5/0.9 of PROGrasp, LiteralGrasp, A-int-only, SilentGrasp, Random, GDH on val and
the upper bound), Table 4.4 (questions until IoU > 0.5) and the λ × T sweep of Fig. 4.5 → online
actors grasp ``online.episodes`` test-seen scenes with SilentGrasp, LiteralGrasp and PROGrasp →
Table 4.5 (object discovery / grasp success, ambiguous and non-ambiguous scenes). Each stage, each
split and each method within it is an MLflow run nested under the job's run; ``resume=<run_id>``
continues an interrupted job from its last finished stage in the same run (see docs/prograsp.md).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from ela.models.clip.model import ClipConfig
from ela.platform.config import ConfigError
from ela.sim.prograsp.grasping import GraspConfig
from ela.workers.prograsp.evaluator import EvalConfig
from ela.workers.prograsp.online_actors import OnlineEvalConfig
from ela.workers.prograsp.train import ModuleTrainConfig, ProposalConfig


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
class PrograspEvalConfig:
    preset: str = "default"  # orchestration/prograsp/conf/<preset>.yaml, merged under the command line
    resume: str = ""  # the MLflow run id of an interrupted job to continue
    experiment: str = "prograsp"  # MLflow experiment
    sizes: IMDialSimSizes = field(default_factory=IMDialSimSizes)  # records per split
    image_size: int = 128  # px, square IM-Dial-sim images
    data_dir: str = ""  # an IM-Dial-sim directory made earlier (split JSON, images, scenes) to use instead
    clip: ClipConfig = field(default_factory=ClipConfig)  # the backbone of the crop and text features
    clip_pretrain: bool = False  # use the tiny CLIP pretrained on the sim's pairs (built once, cached)
    features: ProposalConfig = field(default_factory=ProposalConfig)  # how proposals are cut and encoded
    train: ModuleTrainConfig = field(default_factory=ModuleTrainConfig)  # VG, Q-gen, A-int training
    eval: EvalConfig = field(
        default_factory=EvalConfig
    )  # Algorithm 1's modules at test time; eval.rounds = T
    lam: float = 0.9  # PROGrasp's λ (§4.5.1: 0.9 is best)
    sweep_lams: list[float] = field(default_factory=lambda: [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0])  # Fig. 4.5
    online: OnlineEvalConfig = field(default_factory=OnlineEvalConfig)  # Table 4.5's episodes
    grasp: GraspConfig = field(default_factory=GraspConfig)  # how the online episodes grasp a box
    actors: int = 2  # evaluation actors (offline and online)
    shard_size: int = 20  # records per evaluation shard
    seed: int = 0  # data, initialization, dialogs


def parse(argv: list[str]) -> PrograspEvalConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides."""
    from ela.platform.config import load_config, preset_path

    preset = next((a.split("=", 1)[1] for a in argv if a.startswith("preset=")), "default")
    cfg = load_config(PrograspEvalConfig, preset_path("prograsp", preset), [*argv, f"preset={preset}"])
    return check(cfg)


def check(cfg: PrograspEvalConfig) -> PrograspEvalConfig:
    """``cfg`` if the values that no type says are sound; else ConfigError naming the key."""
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
    return cfg


def main(argv: list[str] | None = None) -> int:
    from ela.orchestration.prograsp.stages import PrograspJob

    cfg = parse(list(sys.argv[1:] if argv is None else argv))
    with PrograspJob(cfg) as job:
        job.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
