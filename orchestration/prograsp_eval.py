"""PROGrasp (chapter 4, §4.5): train VG, Q-gen and A-int on IM-Dial-sim, evaluate target discovery
against the simulated user offline and grasp online in the sim.

    ray job submit --address "$(ela cluster address)" --working-dir . \\
        --runtime-env-json "$(ela cluster runtime-env)" -- \\
        python orchestration/prograsp_eval.py [key=value ...]

Stages: IM-Dial-sim (one Ray task per split) → CLIP → proposal features (one task per split) → the
three modules (three tasks at once) → the offline check (VG's and A-int's grounding on val's gold
rounds beside chance) → evaluation actors over shards of every split's records → Table 4.1
(Acc@0.5/0.9 of PROGrasp, LiteralGrasp, A-int-only, SilentGrasp, GDH on val, the random proposal and
random candidate baselines and the upper bound), Table 4.4 (questions until IoU > 0.5) and the λ × T
sweep of Fig. 4.5 → online actors grasp ``online.episodes`` test-seen scenes with SilentGrasp,
LiteralGrasp, PROGrasp and a random proposal → Table 4.5 (object discovery / grasp success,
ambiguous and non-ambiguous scenes). ``seeds=N`` trains and evaluates N times (seeds seed..seed+N-1)
on the same data. The job ends with the findings (``report/findings.{json,md}``): chapter 4's
claims and the baseline margins, each with its 95% interval over paired records or scenes, pooled
over the seeds. Each stage, each split and each method within it is an MLflow run nested under the
job's run; ``resume=<run_id>`` continues an interrupted job from its last finished stage in the same
run (see docs/prograsp.md).

The config tree is ``PrograspEvalConfig`` (orchestration/prograsp/config.py), the stages
``PrograspJob`` (orchestration/prograsp/stages.py), both on the staged-job base of orchestration/job.py.
"""

from __future__ import annotations

import sys

from ela.orchestration.prograsp.config import IMDialSimSizes, PrograspEvalConfig, check, parse

__all__ = ["IMDialSimSizes", "PrograspEvalConfig", "check", "main", "parse"]


def main(argv: list[str] | None = None) -> int:
    from ela.orchestration.job import run_job
    from ela.orchestration.prograsp.stages import PrograspJob

    return run_job(PrograspJob, parse, argv)


if __name__ == "__main__":
    sys.exit(main())
