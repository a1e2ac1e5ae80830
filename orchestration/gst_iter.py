"""GST end to end (chapter 3): the main job of ela.

    ray job submit --address "$(ela cluster address)" --working-dir . \
        --runtime-env-json "$(ela cluster runtime-env)" -- python orchestration/gst_iter.py [key=value ...]

Stages: SimDial scenes → CLIP → image regions → gold dialogs → teacher and questioner → in-domain
image retrieval → for each iteration: generate silver dialogs (questioner and teacher actors) →
perplexity filter → student on gold + all silver with MCR → VisDial evaluation → the student becomes
the next teacher. Each stage is an MLflow run nested under the job's run; ``resume=<run_id>``
continues an interrupted job from its last finished stage in the same run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from ela.models.clip import ClipConfig
from ela.models.decoding import SamplingConfig
from ela.orchestration.gst_import import VisDialFiles
from ela.platform.bus import BusConfig
from ela.workers.gst import DialogTrainConfig
from ela.workers.gst_data import SimDialConfig


@dataclass
class GSTConfig:
    preset: str = "default"  # orchestration/conf/gst/<preset>.yaml, merged under the command line
    resume: str = ""  # the MLflow run id of an interrupted job to continue
    experiment: str = "gst"  # MLflow experiment
    data: SimDialConfig = field(default_factory=SimDialConfig)
    visdial: VisDialFiles = field(default_factory=VisDialFiles)  # real VisDial instead of SimDial
    clip: ClipConfig = field(default_factory=ClipConfig)
    clip_pretrain: bool = True  # use the tiny CLIP pretrained on the sim's pairs (built once, cached)
    dialog: DialogTrainConfig = field(default_factory=DialogTrainConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    student_epochs: int = 0  # passes over gold + silver for each student (0 = dialog.epochs)
    iterations: int = 3  # GST iterations; each student becomes the next teacher (§3.3)
    gold_fraction: float = 1.0  # share of the gold training dialogs used (low-data regime: 0.01-0.3)
    silver_per_gold: float = 0.0  # > 0: retrieve this many unlabeled images per gold dialog (5 in §3.5.3)
    retrieve: int = 300  # M, the unlabeled images IIR keeps (when silver_per_gold is 0)
    iir: bool = True  # False: take M images from the pool at random (the "without IIR" ablation)
    ppl: bool = True  # perplexity-based data selection (False: the "without PPL" ablation)
    tau: float = 50.0  # the PPL threshold τ (§3.4.4)
    mcr: bool = True  # multimodal consistency regularization (False: the "without MCR" ablation)
    rounds: int = 10  # rounds per generated dialog
    actors: int = 2  # generator actors
    shard_size: int = 25  # images per generation shard
    samples: int = 3  # validation images drawn with their gold and silver dialogs per iteration
    judge_images: int = 40  # validation scenes for the automated human evaluation (§3.7)
    robustness: bool = True  # the attacks of §3.6 on the teacher and every student, at the end
    epsilons: list[float] = field(default_factory=lambda: [0.01, 0.02, 0.05, 0.1])  # FGSM ε (Fig. 3.3)
    mask_rates: list[float] = field(default_factory=lambda: [0.1, 0.2, 0.3, 0.4])  # random token attack
    attack_seeds: int = 5  # seeds of the random token attack (Table 3.4)
    mlm_steps: int = 300  # training steps of the dialog MLM that recovers masked history tokens
    bus: BusConfig = field(default_factory=BusConfig)
    telemetry: bool = True  # publish progress on the zenoh bus (never blocks the work)
    seed: int = 0


def parse(argv: list[str]) -> GSTConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides."""
    from ela.platform.config import load_config, preset_path

    preset = next((a.split("=", 1)[1] for a in argv if a.startswith("preset=")), "default")
    return load_config(GSTConfig, preset_path("gst", preset), [*argv, f"preset={preset}"])


def main(argv: list[str] | None = None) -> int:
    from ela.orchestration.gst_stages import GSTJob

    cfg = parse(list(sys.argv[1:] if argv is None else argv))
    with GSTJob(cfg) as job:
        job.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
