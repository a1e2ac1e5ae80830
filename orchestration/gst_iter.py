"""GST end to end (chapter 3): the main job of ela.

    ray job submit --address "$(ela cluster address)" --working-dir . \
        --runtime-env-json "$(ela cluster runtime-env)" -- python orchestration/gst_iter.py [key=value ...]

Stages: SimDial scenes → CLIP → image regions → gold dialogs → teacher and questioner → in-domain
image retrieval → for each iteration: generate silver dialogs (questioner and teacher actors) →
perplexity filter → student on gold + all silver with MCR → VisDial evaluation → the student becomes
the next teacher. Each stage is an MLflow run nested under the job's run; ``resume=<run_id>``
continues an interrupted job from its last finished stage in the same run.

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
