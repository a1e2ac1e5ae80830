"""The three smoke jobs on a two-node Ray cluster: `ela cluster up` plus a second node that joined it,
submitted with `ray job submit`, their actors placed on both nodes (two_nodes.py, in a network
namespace of its own so that both nodes stay on 127.0.0.1)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

TWO_NODES = Path(__file__).parent / "two_nodes.py"
JOBS = ("gst", "prograsp", "cliprt")


@pytest.mark.slow
def test_each_smoke_job_runs_with_its_actors_on_both_nodes(tmp_path):
    if shutil.which("unshare") is None:
        pytest.fail("util-linux's unshare is needed: the two nodes run in a network namespace of their own")
    proc = subprocess.run(
        ["unshare", "-rn", sys.executable, str(TWO_NODES), str(tmp_path), *JOBS],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert (tmp_path / "result.json").exists(), (proc.stdout + proc.stderr)[-4000:]
    result = json.loads((tmp_path / "result.json").read_text())
    assert len(result.get("nodes", [])) == 2, (proc.stdout + proc.stderr)[-4000:]
    for job in JOBS:
        ran = result["jobs"][job]
        assert ran["ok"], ran["log_tail"]
        spread = {cls for cls, nodes in ran["actor_nodes"].items() if set(nodes) == set(result["nodes"])}
        assert spread, f"{job}: no actor class ran on both nodes: {ran['actor_nodes']}"
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
