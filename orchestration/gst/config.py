"""The GST job's config tree: the component configs as its nodes, a preset and ``key=value`` overrides."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from ela.models.clip.model import ClipConfig
from ela.models.decoding import SamplingConfig
from ela.models.gst.iir import IIRConfig
from ela.orchestration.gst.findings import ABLATIONS, FindingsConfig
from ela.orchestration.gst.visdial_import import VisDialFiles
from ela.orchestration.job import JobConfig, load_job_config
from ela.platform.checks import above, at_least, fraction, non_empty, probability
from ela.workers.gst.data import SimDialConfig
from ela.workers.gst.learner import DialogTrainConfig


@dataclass
class RetrievalConfig(IIRConfig):
    """IIR as the job runs it (§3.3): IIRConfig's Gaussian fit and M, and the "without IIR" switch."""

    top_m: int = at_least(1, default=300)  # M, the unlabeled images IIR keeps (when silver_per_gold is 0)
    enabled: bool = True  # False: take M images from the pool at random (the "without IIR" ablation)


ARMS = tuple(ABLATIONS)  # the ablations a sweep runs: no-ppl, no-mcr, no-iir


@dataclass
class SweepConfig:
    """Table 3.2's ablations and Table 3.3's other gold share as arms of the same job, run after its
    main path and read by its findings (orchestration/gst/sweep.py): one job, one findings report."""

    # iteration 1 again from the same teacher without one part: no-ppl (every silver answer kept),
    # no-mcr (the student without MCR), no-iir (the unlabeled images drawn at random)
    arms: list[str] = field(default_factory=list)
    # > 0: the low-data arm: teacher, questioner and iteration 1 on this smaller share of the gold
    # dialogs (a prefix of the job's own), beside the job's gold_fraction; 0: none
    gold_fraction: float = probability(default=0.0)

    def __post_init__(self) -> None:
        unknown = [a for a in self.arms if a not in ARMS]
        twice = sorted({a for a in self.arms if self.arms.count(a) > 1})
        if unknown or twice:
            what = f"no arm {', '.join(unknown)}" if unknown else f"{', '.join(twice)} given twice"
            raise ValueError(
                f"sweep.arms={self.arms}: {what}; expected distinct names among {', '.join(ARMS)}"
            )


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
    # most passes over gold + silver for each student (0 = dialog.epochs)
    student_epochs: int = at_least(0, default=0)
    # True: each student starts from its teacher's weights, so it has seen the gold dialogs at least as
    # often as its teacher (False: from a random initialization)
    student_warm_start: bool = True
    iterations: int = at_least(1, default=3)  # GST iterations; each student becomes the next teacher (§3.3)
    # training seeds: teacher, questioner and students trained this many times (seed + k)
    seeds: int = at_least(1, default=1)
    # share of the gold training dialogs used (low-data regime: 0.01-0.3)
    gold_fraction: float = fraction(default=1.0)
    # > 0: retrieve this many unlabeled images per gold dialog (5 in §3.5.3)
    silver_per_gold: float = at_least(0, default=0.0)
    iir: RetrievalConfig = field(default_factory=RetrievalConfig)  # in-domain image retrieval
    ppl: bool = True  # perplexity-based data selection (False: the "without PPL" ablation)
    tau: float = above(0, default=50.0)  # the PPL threshold τ (§3.4.4: 50, for VisDial's vocabulary)
    # > 0: τ is fitted instead, as the perplexity below which this share of iteration 1's silver
    # answers lies (§3.4.2 kept 32% of VisDial's), and kept for later iterations; 0: τ as given
    tau_keep: float = probability(default=0.0)
    rounds: int = at_least(1, default=10)  # rounds per generated dialog
    # SimDial: a generated question that is none of SimDial's forms (sim/gst/question_forms.py) is
    # asked again up to this many times (0: never; real VisDial: never)
    reask: int = at_least(0, default=3)
    actors: int = at_least(1, default=2)  # generator actors
    shard_size: int = at_least(1, default=25)  # images per generation shard
    # validation images drawn with their gold and silver dialogs per iteration
    samples: int = at_least(1, default=3)
    judge_images: int = at_least(1, default=40)  # validation scenes for the automated human evaluation (§3.7)
    robustness: bool = True  # the attacks of §3.6 on the teacher and every student, at the end
    # val dialogs the attacks score, one dense round each drawn by seed (0: all)
    robustness_dialogs: int = at_least(0, default=0)
    epsilons: list[float] = non_empty(above(0), factory=lambda: [0.01, 0.02, 0.05, 0.1])  # FGSM ε (Fig. 3.3)
    # random token attack
    mask_rates: list[float] = non_empty(fraction(), factory=lambda: [0.1, 0.2, 0.3, 0.4])
    attack_seeds: int = at_least(1, default=5)  # seeds of the random token attack (Table 3.4)
    # training steps of the dialog MLM that recovers masked history tokens
    mlm_steps: int = at_least(1, default=300)
    findings: FindingsConfig = field(default_factory=FindingsConfig)  # other runs' arms, resampling
    sweep: SweepConfig = field(default_factory=SweepConfig)  # ablation arms run inside this job

    def __post_init__(self) -> None:
        sweep, findings = self.sweep, self.findings
        if sweep.gold_fraction and not sweep.gold_fraction < self.gold_fraction:
            raise ValueError(
                f"sweep.gold_fraction={sweep.gold_fraction:g}: expected less than the job's "
                f"gold_fraction={self.gold_fraction:g} (the low-data arm has less gold)"
            )
        switches = {"no-ppl": ("ppl", self.ppl), "no-mcr": ("dialog.mcr", self.dialog.mcr),
                    "no-iir": ("iir.enabled", self.iir.enabled)}  # fmt: skip
        off = [f"{arm} ({switches[arm][0]}=false)" for arm in sweep.arms if not switches[arm][1]]
        if off:
            raise ValueError(f"sweep.arms={sweep.arms}: the job itself runs {', '.join(off)}; an arm "
                             "removes a part the job's main path has")  # fmt: skip
        given = {"no-ppl": findings.no_ppl, "no-mcr": findings.no_mcr, "no-iir": findings.no_iir}
        both = [f"findings.{a.replace('-', '_')} and sweep.arms={a}" for a in sweep.arms if given[a]]
        if sweep.gold_fraction and findings.regime:
            both.append(f"findings.regime and sweep.gold_fraction={sweep.gold_fraction:g}")
        if both:
            raise ValueError(f"{'; '.join(both)}: each names the same arm; give one of the two")


def role_params(cfg: GSTConfig, role: str, k: int = 0, iteration: int = 0) -> dict[str, Any]:
    """The MLflow params of a dialog model's training stage: its ``role`` (teacher, questioner,
    student), the GST ``iteration`` it belongs to (0: before the first), its training seed and epochs,
    MCR and the share of gold dialogs; a student's also how its silver data was chosen (PPL with τ,
    IIR). Training seed index ``k``."""
    student = role == "student"
    epochs = cfg.student_epochs if student and cfg.student_epochs else cfg.dialog.epochs
    out = {"role": role, "iteration": iteration, "seed": cfg.dialog.seed + k, "epochs": epochs,
           "patience": cfg.dialog.patience, "holdout": cfg.dialog.holdout, "mcr": cfg.dialog.mcr,
           "gold_fraction": cfg.gold_fraction}  # fmt: skip
    if student:
        out |= {
            "ppl": cfg.ppl,
            "tau": cfg.tau,
            "tau_keep": cfg.tau_keep,
            "iir": cfg.iir.enabled,
            "warm_start": cfg.student_warm_start,
        }
    return out


def parse(argv: list[str]) -> GSTConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides; the job's
    seed reaches the dialog models."""
    cfg = load_job_config(GSTConfig, "gst", argv)  # each value in its field's range (at_least, ...)
    return replace(cfg, dialog=replace(cfg.dialog, seed=cfg.seed))
