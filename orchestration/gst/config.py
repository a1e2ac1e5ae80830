"""The GST job's config tree: the component configs as its nodes, a preset and ``key=value`` overrides."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ela.models.clip.model import ClipConfig
from ela.models.decoding import SamplingConfig
from ela.models.gst.iir import IIRConfig
from ela.orchestration.gst.findings import FindingsConfig
from ela.orchestration.gst.visdial_import import VisDialFiles
from ela.orchestration.job import JobConfig, load_job_config
from ela.platform.config import ConfigError
from ela.workers.gst.data import SimDialConfig
from ela.workers.gst.roles import DialogTrainConfig


@dataclass
class RetrievalConfig(IIRConfig):
    """IIR as the job runs it (§3.3): IIRConfig's Gaussian fit and M, and the "without IIR" switch."""

    top_m: int = 300  # M, the unlabeled images IIR keeps (when silver_per_gold is 0)
    enabled: bool = True  # False: take M images from the pool at random (the "without IIR" ablation)


@dataclass
class GSTConfig(JobConfig):
    experiment: str = "gst"  # MLflow experiment
    data: SimDialConfig = field(default_factory=SimDialConfig)
    visdial: VisDialFiles = field(default_factory=VisDialFiles)  # real VisDial instead of SimDial
    # the CLIP of the image regions: pretrained=ela-sim is the tiny CLIP pretrained on the sim's pairs
    # (built once, cached); else an open_clip tag, a file, or "" for a seeded random init
    clip: ClipConfig = field(default_factory=ClipConfig)
    dialog: DialogTrainConfig = field(default_factory=DialogTrainConfig)  # dialog.mcr: the MCR ablation
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    student_epochs: int = 0  # passes over gold + silver for each student (0 = dialog.epochs)
    iterations: int = 3  # GST iterations; each student becomes the next teacher (§3.3)
    seeds: int = 1  # training seeds: teacher, questioner and students trained this many times (seed + k)
    gold_fraction: float = 1.0  # share of the gold training dialogs used (low-data regime: 0.01-0.3)
    silver_per_gold: float = 0.0  # > 0: retrieve this many unlabeled images per gold dialog (5 in §3.5.3)
    iir: RetrievalConfig = field(default_factory=RetrievalConfig)  # in-domain image retrieval
    ppl: bool = True  # perplexity-based data selection (False: the "without PPL" ablation)
    tau: float = 50.0  # the PPL threshold τ (§3.4.4)
    rounds: int = 10  # rounds per generated dialog
    actors: int = 2  # generator actors
    shard_size: int = 25  # images per generation shard
    samples: int = 3  # validation images drawn with their gold and silver dialogs per iteration
    judge_images: int = 40  # validation scenes for the automated human evaluation (§3.7)
    robustness: bool = True  # the attacks of §3.6 on the teacher and every student, at the end
    robustness_dialogs: int = 0  # val dialogs the attacks score, one dense round each drawn by seed (0: all)
    epsilons: list[float] = field(default_factory=lambda: [0.01, 0.02, 0.05, 0.1])  # FGSM ε (Fig. 3.3)
    mask_rates: list[float] = field(default_factory=lambda: [0.1, 0.2, 0.3, 0.4])  # random token attack
    attack_seeds: int = 5  # seeds of the random token attack (Table 3.4)
    mlm_steps: int = 300  # training steps of the dialog MLM that recovers masked history tokens
    findings: FindingsConfig = field(default_factory=FindingsConfig)  # other runs' arms, resampling


def parse(argv: list[str]) -> GSTConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides; the job's
    seed reaches the dialog models."""
    cfg = load_job_config(GSTConfig, "gst", argv)
    if cfg.seeds < 1:
        raise ConfigError(f"key 'seeds': value {cfg.seeds!r} is not valid (expected at least 1 seed)",
                          key="seeds", value=cfg.seeds, expected="an integer >= 1")  # fmt: skip
    return replace(cfg, dialog=replace(cfg.dialog, seed=cfg.seed))
