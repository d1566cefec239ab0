"""Independent jobs over the cores: every job's result comes back once, in this process or in worker processes, with its progress."""

from __future__ import annotations

import pytest

from study.experiment.parallel import BackendError, run_jobs


def _square(job, queue=None) -> tuple[int, int]:
    if queue is not None:
        queue.put(1)  # one unit of progress per job, reported while it runs
    return job, job * job


@pytest.mark.parametrize("workers", [1, 2])
def test_every_job_comes_back_once_with_its_progress(workers: int) -> None:
    ticks = []
    results = sorted(run_jobs(_square, list(range(6)), workers, progress=ticks.append))
    assert results == [(k, k * k) for k in range(6)]
    assert sum(ticks) == 6


def test_an_unknown_backend_is_named() -> None:
    with pytest.raises(BackendError, match="unknown backend 'slurm'"):
        list(run_jobs(_square, [1], 1, backend="slurm"))
