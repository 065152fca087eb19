"""Where a reproduction's jobs run: in this process, in local worker processes, or on a Ray cluster.

Each executor takes the jobs and yields ``(job, record)`` as they finish, in any order. The jobs are independent,
so every executor gives the same records (up to wall times); only the placement of the work differs.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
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


STOP_GRACE_SECONDS = 10.0
"""How long a worker told to stop (SIGTERM) may take to write its checkpoint before it is killed."""
WATCH_SECONDS = 1.0
"""How often a worker checks that the reproduction that started it is still there."""
PR_SET_PDEATHSIG = 1  # linux/prctl.h

_parent: int | None = None  # in a worker: the pid of the reproduction that started it


def _worker_init(parent: int) -> None:
    """Set up a worker process: one core per job, and it never outlives the reproduction that started it.

    On Linux the kernel sends the worker SIGTERM when its parent dies (``PR_SET_PDEATHSIG``), ``kill -9``
    included; elsewhere, and as a second line, a thread notices that the parent is gone and stops the worker.
    SIGINT is ignored: Ctrl-C reaches the whole process group, and the parent stops its workers itself.
    """
    global _parent
    os.environ["OMP_NUM_THREADS"] = "1"  # one core per job: the workers share the machine
    _parent = parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the watch thread alone
            pass
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="covermove-watch-parent", daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCH_SECONDS)
    os.kill(os.getpid(), signal.SIGTERM)  # a job may write its checkpoint on the way out
    time.sleep(STOP_GRACE_SECONDS)
    os._exit(1)


def _run_in_worker(job_data: dict[str, Any], out: str) -> dict[str, Any]:
    """:func:`run_job` in a worker; a worker whose parent is gone, or whose job was interrupted, takes no more
    jobs (their records would reach no one)."""
    if _parent is not None and os.getppid() != _parent:
        os._exit(1)
    try:
        return run_job(job_data, out)
    except BaseException:  # SIGTERM or SIGINT turned into an exception by the job: this worker is done
        os._exit(1)


class LocalWorkers:
    """A pool of worker processes on this machine, one job per core.

    Interrupted (Ctrl-C, SIGTERM, or the consumer stops early), it terminates its workers — SIGTERM, then
    SIGKILL after :data:`STOP_GRACE_SECONDS` — so that nothing keeps writing into the output folder, and the
    records of the jobs that finished are all that remain of this session's work.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.description = f"{workers} local worker process{'es' if workers > 1 else ''}"

    def run(self, jobs: Sequence[Job], out: str) -> Iterator[tuple[Job, dict[str, Any]]]:
        context = multiprocessing.get_context("spawn")  # no forked copies of torch's or Ray's threads
        pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),))
        pending: dict[Future, Job] = {pool.submit(_run_in_worker, job.to_json(), out): job for job in jobs}
        finished = False
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    job = pending.pop(future)
                    try:
                        record = future.result()
                    except BrokenProcessPool:
                        running = ", ".join(sorted(j.id for j in [job, *pending.values()]))
                        raise CovermoveError(
                            "a worker process died (killed from outside, or out of memory) while these jobs were "
                            f"pending: {running}; the finished jobs are kept: rerun the same command to resume"
                        ) from None
                    yield job, record
            finished = True
        finally:
            if finished:
                pool.shutdown(wait=True)
            else:  # interrupted: stop every worker; what has not finished runs again on the next call
                _stop(pool)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the workers (SIGTERM, then SIGKILL after the grace period).

    Then wait for the pool's manager thread, which notices the dead workers and closes the pool's wake-up pipe: left
    running, it races the interpreter's exit hook, which writes to that pipe ("Bad file descriptor" on stderr)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # no public list of the workers
    manager = getattr(pool, "_executor_manager_thread", None)  # nor of its thread; shutdown forgets it
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + STOP_GRACE_SECONDS
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
    for process in processes:
        if process.is_alive():
            process.kill()
            process.join(5.0)
    if manager is not None:
        manager.join(STOP_GRACE_SECONDS)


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
