"""The job tests' shared cluster: one `ela cluster up` for the session, `ela cluster down` at its end."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from jobs import JobCluster


@pytest.fixture(scope="session")
def job_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[JobCluster]:
    cluster = JobCluster(tmp_path_factory.mktemp("job-cluster"))
    cluster.up()
    try:
        yield cluster
    finally:
        cluster.down()
