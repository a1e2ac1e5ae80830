"""GST end to end (chapter 3): the main job of ela.

    ray job submit --address "$(ela cluster address)" --working-dir . \
        --runtime-env-json "$(ela cluster runtime-env)" -- python orchestration/gst_iter.py [key=value ...]

Stages: SimDial scenes → CLIP → image regions → gold dialogs (dense relevance on every val/test
round) → the reference baselines (text-only answer prior, random ranking) → in-domain image retrieval →
teacher and questioner → VisDial evaluation and the offline check (the teacher's NDCG margin over the
answer prior) → for each iteration: generate silver dialogs (questioner and teacher actors) →
perplexity filter → student on gold + all silver with MCR → VisDial evaluation → the student becomes
the next teacher → the attacks of §3.6. ``seeds=N`` trains the models N times (stages ``seed<k>/…``).
``sweep.arms=[no-ppl,no-mcr,no-iir]`` and ``sweep.gold_fraction=F`` then run Table 3.2's ablations and
Table 3.3's low-data regime as arms of the same job (orchestration/gst/sweep.py), their rows in its
findings.
The job ends with the findings report (orchestration/gst/findings.py: every claim of chapter 3 with its
95% interval over paired val rounds, ``report/findings.{json,md}``), its table the last thing in the
log. Each stage is an MLflow run nested under the job's run; ``resume=<run_id>`` continues an
interrupted job from its last finished stage in the same run (and recomputes the findings, e.g. with
``findings.no_ppl=<run id>`` of an ablation run set).

The config tree is ``GSTConfig`` (orchestration/gst/config.py), the stages ``GSTJob``
(orchestration/gst/stages.py), both on the staged-job base of orchestration/job.py.
"""

from __future__ import annotations

import sys

from ela.orchestration.gst.config import GSTConfig, parse

__all__ = ["GSTConfig", "main", "parse"]


def main(argv: list[str] | None = None) -> int:
    from ela.orchestration.gst.stages import GSTJob
    from ela.orchestration.job import run_job

    return run_job(GSTJob, parse, argv)


if __name__ == "__main__":
    sys.exit(main())
