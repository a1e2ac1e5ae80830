"""PROGrasp offline (chapter 4, §4.5.1): train VG, Q-gen and A-int on IM-Dial-sim and evaluate target
discovery against the simulated user.

    ray job submit --address "$(ela cluster address)" --working-dir . \\
        --runtime-env-json "$(ela cluster runtime-env)" -- \\
        python orchestration/prograsp_eval.py [key=value ...]

Stages: IM-Dial-sim (one Ray task per split) → CLIP → proposal features (one task per split) → the
three modules (three tasks at once) → evaluation actors over shards of every split's records →
Table 4.1 (Acc@0.5/0.9 of PROGrasp, LiteralGrasp, A-int-only, SilentGrasp, Random, GDH on val and
the upper bound), Table 4.4 (questions until IoU > 0.5) and the λ × T sweep of Fig. 4.5. Each stage,
each split and each method within it is an MLflow run nested under the job's run; ``resume=<run_id>``
continues an interrupted job from its last finished stage in the same run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from ela.models.clip import ClipConfig
from ela.workers.prograsp_eval_actors import EvalConfig
from ela.workers.prograsp_train import FeatureConfig, ModuleTrainConfig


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
    preset: str = "default"  # orchestration/conf/prograsp/<preset>.yaml, merged under the command line
    resume: str = ""  # the MLflow run id of an interrupted job to continue
    experiment: str = "prograsp"  # MLflow experiment
    sizes: IMDialSimSizes = field(default_factory=IMDialSimSizes)  # records per split
    image_size: int = 128  # px, square IM-Dial-sim images
    data_dir: str = ""  # an IM-Dial-sim directory made earlier (split JSON, images, scenes) to use instead
    clip: ClipConfig = field(default_factory=ClipConfig)  # the backbone of the crop and text features
    clip_pretrain: bool = False  # use the tiny CLIP pretrained on the sim's pairs (built once, cached)
    features: FeatureConfig = field(default_factory=FeatureConfig)  # how proposals are cut and encoded
    train: ModuleTrainConfig = field(default_factory=ModuleTrainConfig)  # VG, Q-gen, A-int training
    eval: EvalConfig = field(
        default_factory=EvalConfig
    )  # Algorithm 1's modules at test time; eval.rounds = T
    lam: float = 0.9  # PROGrasp's λ (§4.5.1: 0.9 is best)
    sweep_lams: list[float] = field(default_factory=lambda: [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0])  # Fig. 4.5
    actors: int = 2  # evaluation actors
    shard_size: int = 20  # records per evaluation shard
    seed: int = 0  # data, initialization, dialogs


def parse(argv: list[str]) -> PrograspEvalConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides."""
    from ela.platform.config import load_config, preset_path

    preset = next((a.split("=", 1)[1] for a in argv if a.startswith("preset=")), "default")
    return load_config(PrograspEvalConfig, preset_path("prograsp", preset), [*argv, f"preset={preset}"])


def main(argv: list[str] | None = None) -> int:
    from ela.orchestration.prograsp_stages import PrograspJob

    cfg = parse(list(sys.argv[1:] if argv is None else argv))
    with PrograspJob(cfg) as job:
        job.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
