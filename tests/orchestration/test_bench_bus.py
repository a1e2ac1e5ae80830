"""``ela bench bus`` runs end to end on loopback (a smoke run; figures are not asserted)."""

from __future__ import annotations

import os
import re
import subprocess
import sys


def test_bench_bus_prints_every_case_and_the_ratio(tmp_path):
    env = dict(os.environ, COLUMNS="200", ELA_HOME=str(tmp_path))
    cmd = [sys.executable, "-m", "ela.orchestration.cli", "bench", "bus", "--seconds", "0.3"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    for case in ("json-1KB", "png-64x64", "no-sub", "slow-sub"):
        assert case in out.stdout
    ratio = re.search(r"slow-sub \(10 ms/msg\) / no-sub: [\d,]+ / [\d,]+ = ([\d.]+)", out.stdout)
    assert ratio is not None, out.stdout
    # The slow subscriber takes 100 msg/s; a publisher that waited for it would be at a ratio near 0.
    assert float(ratio.group(1)) > 0.05
