"""Independent jobs run over the cores: in this process, in worker processes, or as tasks on a local Ray instance.

A job is ``fn(job, queue)``: ``queue`` (``put(k)``) carries its progress back while it runs (a
lap at a time) where the backend allows, else it is None and the caller counts finished jobs.
Results come back as jobs finish, not in order.
"""

from __future__ import annotations

import multiprocessing
import queue as queue_module
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

BACKENDS = ("process", "ray")


class BackendError(ValueError):
    """A backend that is unknown or not installed."""


class _Direct:
    """A queue stand-in that passes progress on at once (jobs run in this process)."""

    def __init__(self, progress) -> None:
        self.progress = progress

    def put(self, k: int) -> None:
        if self.progress is not None:
            self.progress(k)


def _drain(q, progress) -> None:
    while True:
        try:
            k = q.get_nowait()
        except queue_module.Empty:
            return
        if progress is not None:
            progress(k)


def run_jobs(fn, jobs: list, workers: int, backend: str = "process", progress=None):
    """Yield ``fn(job, queue)`` of every job as it finishes, over ``workers`` cores.
    ``progress(k)`` is called as jobs report through their queue."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if not jobs:
        return
    if backend == "ray":
        yield from _ray(fn, jobs, workers)
        return
    if workers <= 1 or len(jobs) == 1:
        direct = _Direct(progress)
        for job in jobs:
            yield fn(job, direct)
        return
    manager = multiprocessing.Manager()
    try:
        q = manager.Queue()
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            pending = {pool.submit(fn, job, q) for job in jobs}
            try:
                while pending:
                    done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                    _drain(q, progress)
                    for future in done:
                        yield future.result()
            finally:
                for future in pending:
                    future.cancel()
        _drain(q, progress)
    finally:
        manager.shutdown()


def _ray(fn, jobs: list, workers: int):
    """The jobs as Ray tasks on a local instance listening on loopback only (the optional
    extra ``ray``)."""
    try:
        import ray
    except ImportError:
        raise BackendError("the ray backend needs Ray: pip install 'trackcoach[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                 log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(num_cpus=1)(fn)
        pending = [task.remote(job, None) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()
