"""A tiny job for test_job_submit.py: connect, run remote tasks, write into ELA_HOME, log to MLflow."""

from __future__ import annotations

import json
import os

import ray

from ela.platform.cluster import connect
from ela.platform.home import local_home
from ela.platform.tracking import Tracker


@ray.remote
def square(x: int) -> int:
    return x * x


def main() -> None:
    connect()
    values = ray.get([square.remote(i) for i in range(5)])
    result = {
        "values": values,
        "cpus": ray.cluster_resources().get("CPU"),
        "cwd": os.getcwd(),
        "files": sorted(os.listdir(".")),
    }
    (local_home() / "job_result.json").write_text(json.dumps(result))
    tracker = Tracker("job-submit", run_name="job")
    with tracker.stage("square"):
        tracker.log_metrics({"sum": float(sum(values))}, step=1)
    tracker.end()


if __name__ == "__main__":
    main()
