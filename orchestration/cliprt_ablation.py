"""The CLIP-RT ablation study (PAPER.md §5.4-5.5, Fig. 5.26) as one job:

    ray job submit --address "$(ela cluster address)" --working-dir . \
        --runtime-env-json "$(ela cluster runtime-env)" -- \
        python orchestration/cliprt_ablation.py [key=value ...]

Stages: collect teleoperated demonstrations of the study's tasks (or read ``dataset=<index>``) → STD
augments each (3 extra trajectories) → ``heldout`` keeps whole demonstration episodes out of every
finetuning (``learner.heldout_fraction``) and scores the majority-action baseline on their steps →
broad pretraining data from the Common tasks (7-D actions converted to language) → pretrain CLIP-RT
(``pretrain``) and, for CLIP-RT-Action, pretrain it on the same data with opaque supervision
(``pretrain_action``) → for each variant, finetune from its pretraining checkpoint (every weight, the
logit scale and bias), check it offline (held-out top-1 step accuracy beside the majority action's,
with its paired interval, in the log before any trial) and evaluate it in closed loop:

    cliprt          pretrained, finetuned on teleoperation + STD data
    cliprt_action   the same with actions as opaque tokens ("action 17"), in pretraining too
    cliprt_passive  the same as cliprt without STD (teleoperation only)
    cliprt_zero     pretraining only (the pretrain checkpoint itself)
    bc              the pretrained encoders with a classifier head over the 50 ids (models/cliprt/bc.py)
    random          the reference baseline: uniform seeded draws among the vocabulary's actions

Each stage and each variant is an MLflow run nested under the study's run; a variant logs
``success/<family>/<task>``, ``success/common``, ``success/novel``, ``control_hz`` and its training
curves (``train/*`` per epoch), and a learned one its offline check (``heldout/*``). Every variant runs
the same trials (scene seeds ``eval.seed + i``). The study's run gets the Fig. 5.26 chart, the summary
table and the findings (``report/findings.{json,md}``, orchestration/cliprt/findings.py): Fig. 5.26's
claims on Common and Novel and every learned variant's margins over the majority action and the random
policy, each with its 95% interval over paired units; the job's log ends with their table.
``seeds=N`` trains every pretraining and variant N times (seeds ``seed + k``) on the same data, held-out
steps and trials, and the findings pool them.
State lives in the run store's ``state.json``; ``resume=<run_id>`` continues after the last finished
stage. A pretraining stage runs only when a chosen variant starts from it.

The config tree and the variants are in orchestration/cliprt/config.py, the stages (``CliprtStudy``)
in orchestration/cliprt/study.py, on the staged-job base of orchestration/job.py.
"""

from __future__ import annotations

import argparse
import sys

from ela.orchestration.cliprt.config import (
    PRETRAIN_STAGES,
    VARIANTS,
    CliprtAblationConfig,
    Variant,
    parse,
    resolve,
)

__all__ = ["PRETRAIN_STAGES", "VARIANTS", "CliprtAblationConfig", "Variant", "main", "parse", "resolve"]


def main(argv: list[str] | None = None) -> int:
    from ela.orchestration.cliprt.study import CliprtStudy
    from ela.orchestration.job import run_job

    return run_job(CliprtStudy, parse, argv)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("overrides", nargs="*", help="key=value config overrides (e.g. preset=smoke)")


def run(args: argparse.Namespace) -> int:
    return main(list(args.overrides))


if __name__ == "__main__":
    sys.exit(main())
