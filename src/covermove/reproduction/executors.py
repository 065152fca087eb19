"""Where a reproduction's jobs run: in this process, in local worker processes, or on a Ray cluster.

Each executor takes the jobs and yields ``(job, record)`` as they finish, in any order. The jobs are independent,
so every executor gives the same records (up to wall times); only the placement of the work differs.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from covermove.errors import CovermoveError
from covermove.reproduction.jobs import run_job
from covermove.reproduction.protocol import Job


class Executor(Protocol):
    def run(self, jobs: Sequence[Job], out: str) -> Iterator[tuple[Job, dict[str, Any]]]: ...

    @property
    def description(self) -> str: ...


class InProcess:
    """One job after the other in this process (``--workers 1``; what tests and debuggers want)."""

    description = "in this process"

    def run(self, jobs: Sequence[Job], out: str) -> Iterator[tuple[Job, dict[str, Any]]]:
        for job in jobs:
            yield job, run_job(job.to_json(), out)


def _worker_init() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"  # one core per job: the workers share the machine


class LocalWorkers:
    """A pool of worker processes on this machine, one job per core."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.description = f"{workers} local worker process{'es' if workers > 1 else ''}"

    def run(self, jobs: Sequence[Job], out: str) -> Iterator[tuple[Job, dict[str, Any]]]:
        context = multiprocessing.get_context("spawn")  # no forked copies of torch's or Ray's threads
        pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=_worker_init)
        pending: dict[Future, Job] = {pool.submit(run_job, job.to_json(), out): job for job in jobs}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    job = pending.pop(future)
                    yield job, future.result()
        finally:  # interrupted: drop what has not started; finished records are already stored
            pool.shutdown(wait=False, cancel_futures=True)


class RayCluster:
    """Jobs as Ray tasks of one CPU each, on the cluster at ``address`` (``auto``: a running local cluster;
    ``local``: start a private one on this machine). The output folder must be visible to every node."""

    def __init__(self, address: str) -> None:
        try:
            import ray
        except ImportError:
            raise CovermoveError("--ray needs the package ray: pip install 'covermove[ray]'") from None
        self.ray = ray
        self.address = address
        self.description = f"Ray at {address}"

    def run(self, jobs: Sequence[Job], out: str) -> Iterator[tuple[Job, dict[str, Any]]]:
        ray = self.ray
        started_here = not ray.is_initialized()
        if started_here:
            try:
                if self.address == "local":
                    ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False)
                else:
                    ray.init(address=self.address, log_to_driver=False, configure_logging=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise CovermoveError(f"--ray {self.address}: cannot connect ({str(exc).splitlines()[0]})") from None
        task = ray.remote(num_cpus=1, max_retries=0)(run_job)
        pending = {task.remote(job.to_json(), out): job for job in jobs}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job = pending.pop(ref)
                    yield job, ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()


def executor(workers: int | None, ray_address: str | None) -> Executor:
    """The executor for ``--workers`` and ``--ray`` (default: one worker process per core)."""
    if ray_address is not None:
        return RayCluster(ray_address)
    count = workers if workers is not None else max(1, len(os.sched_getaffinity(0)))
    return InProcess() if count == 1 else LocalWorkers(count)
