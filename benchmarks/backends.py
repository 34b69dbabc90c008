"""Where a sweep's tasks run: in this process, in a pool of local processes, or on Ray.

Each backend first fits every diagnoser the pending tasks need (:func:`~benchmarks.sweep.train_job`,
in parallel where it can), then ships each task with its pickled diagnoser to a worker, which
unpickles a fresh copy (:func:`~benchmarks.sweep.run_task`). Training in the parent's pool rather
than once per worker costs one training per diagnoser instead of one per worker, and the
pickled diagnosers are small (kB) next to an episode's work. Results come back to the caller's
``on_result`` one task at a time, in the order they finish (the store writes each at once).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from benchmarks.sweep import Task, TrainJob, run_task, train_job

BACKENDS = ("serial", "process", "ray")
OnResult = Callable[[Task, dict[str, Any]], None]
OnTrained = Callable[[TrainJob, dict[str, Any]], None]


def _by_key(tasks: Sequence[Task]) -> dict[str | None, list[Task]]:
    out: dict[str | None, list[Task]] = {}
    for task in tasks:
        out.setdefault(task.train_key, []).append(task)
    return out


def _failed_training(result: dict[str, Any], tasks: Sequence[Task], on_result: OnResult) -> None:
    for task in tasks:
        on_result(task, {"status": "failed", "error": result["error"], "task_seconds": 0.0})


def run_serial(jobs: dict[str, TrainJob], tasks: Sequence[Task], on_result: OnResult, on_trained: OnTrained) -> None:
    groups = _by_key(tasks)
    for task in groups.pop(None, []):
        on_result(task, run_task(task, None))
    for key, group in groups.items():
        trained = train_job(jobs[key])
        on_trained(jobs[key], trained)
        if trained["status"] != "done":
            _failed_training(trained, group, on_result)
            continue
        for task in group:
            on_result(task, run_task(task, trained["blob"]))


def run_process(
    jobs: dict[str, TrainJob], tasks: Sequence[Task], on_result: OnResult, on_trained: OnTrained, workers: int
) -> None:
    # forkserver: workers fork from a clean server that has imported the harness once (fast
    # start, and no fork of this process's threads, e.g. the progress bar's).
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["benchmarks.sweep"])
    groups = _by_key(tasks)
    pool = ProcessPoolExecutor(workers, mp_context=ctx)
    try:
        pending: dict[Future, tuple[str, Any]] = {}
        for key in groups:
            if key is not None:
                pending[pool.submit(train_job, jobs[key])] = ("train", key)
        for task in groups.get(None, []):
            pending[pool.submit(run_task, task, None)] = ("task", task)
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                kind, item = pending.pop(future)
                if kind == "task":
                    on_result(item, future.result())
                    continue
                trained = future.result()
                on_trained(jobs[item], trained)
                if trained["status"] != "done":
                    _failed_training(trained, groups[item], on_result)
                    continue
                for task in groups[item]:
                    pending[pool.submit(run_task, task, trained["blob"])] = ("task", task)
    except BaseException:
        # Ctrl-C: stop now. shutdown() alone lets the workers run what is queued (Python < 3.14
        # has no public terminate_workers), and what they finish would not be stored anyway.
        workers_now = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in workers_now:
            process.terminate()
        raise
    pool.shutdown()


def run_ray(
    jobs: dict[str, TrainJob],
    tasks: Sequence[Task],
    on_result: OnResult,
    on_trained: OnTrained,
    workers: int,
    address: str | None = None,
) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError('--backend ray needs Ray: pip install "fdd-bench[ray]"') from None
    address = address or os.environ.get("RAY_ADDRESS")
    # A local Ray sized to --workers, or the cluster at `address` (its own size).
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    ray.init(address=address, **({} if address else {"num_cpus": workers}), **options)
    try:
        train_remote, task_remote = ray.remote(train_job), ray.remote(run_task)
        groups = _by_key(tasks)
        pending: dict[Any, tuple[str, Any]] = {}
        for key in groups:
            if key is not None:
                pending[train_remote.remote(jobs[key])] = ("train", key)
        for task in groups.get(None, []):
            pending[task_remote.remote(task, None)] = ("task", task)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                kind, item = pending.pop(ref)
                result = ray.get(ref)
                if kind == "task":
                    on_result(item, result)
                    continue
                on_trained(jobs[item], result)
                if result["status"] != "done":
                    _failed_training(result, groups[item], on_result)
                    continue
                blob = ray.put(result["blob"])  # shipped to each node once, not once per task
                for task in groups[item]:
                    pending[task_remote.remote(task, blob)] = ("task", task)
    finally:
        ray.shutdown()


def run_tasks(
    backend: str,
    jobs: dict[str, TrainJob],
    tasks: Sequence[Task],
    on_result: OnResult,
    on_trained: OnTrained | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
) -> None:
    """Run ``tasks`` (with the ``jobs`` they need) on ``backend``, reporting each result as it finishes."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    on_trained = on_trained or (lambda job, result: None)
    if backend == "serial":
        run_serial(jobs, tasks, on_result, on_trained)
    elif backend == "process":
        run_process(jobs, tasks, on_result, on_trained, workers)
    else:
        run_ray(jobs, tasks, on_result, on_trained, workers, ray_address)
