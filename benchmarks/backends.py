"""Where a sweep's tasks run: in this process, in a pool of local processes, or on Ray.

Each backend first fits every diagnoser the pending tasks need (:func:`~benchmarks.sweep.train_job`,
in parallel where it can), then ships each task with its pickled diagnoser to a worker, which
unpickles a fresh copy (:func:`~benchmarks.sweep.run_task`). Training in the parent's pool rather
than once per worker costs one training per diagnoser instead of one per worker, and the
pickled diagnosers are small (kB) next to an episode's work. Results come back to the caller's
``on_result`` one task at a time, in the order they finish (the store writes each at once).

No task stops a sweep: whatever a task raises is its failure (``run_task``); one that runs past
``task_timeout`` seconds is stopped and recorded as timed out; one that kills its worker process
is recorded as such, and the worker replaced. A training job has no time limit.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import select
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from benchmarks import sweep
from benchmarks.sweep import Task, TaskTimeout, TrainJob, run_task, train_job
from fdd_envs.core.blas import use_one_blas_thread

BACKENDS = ("serial", "process", "ray")
#: Imported once in the forkserver, so a new worker starts warm (a time limit counts no imports).
PRELOAD = ("fdd_envs.series_plant", "fdd_envs.amb.env", "fdd_envs.intruder.env", "benchmarks.oracle")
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


def _failed(error: str, seconds: float) -> dict[str, Any]:
    return {"status": "failed", "error": error, "task_seconds": seconds}


def _timed_out(limit: float) -> str:
    return f"timed out after {limit:g} s (--task-timeout)"


@contextlib.contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`~benchmarks.sweep.TaskTimeout` in this (main) thread after ``seconds``:
    what the serial backend can do without a process to kill (a hang in C code that never
    returns to Python is not stopped)."""
    if seconds is None or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum: int, frame: Any) -> None:
        raise TaskTimeout(_timed_out(seconds))

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _limited_task(task: Task, blob: bytes | None, limit: float | None) -> dict[str, Any]:
    t0 = time.perf_counter()
    try:
        with time_limit(limit):
            return run_task(task, blob)
    except TaskTimeout as exc:  # expired after run_task returned, before the limit was lifted
        return _failed(str(exc), time.perf_counter() - t0)


def run_serial(
    jobs: dict[str, TrainJob],
    tasks: Sequence[Task],
    on_result: OnResult,
    on_trained: OnTrained,
    task_timeout: float | None = None,
) -> None:
    groups = _by_key(tasks)
    for task in groups.pop(None, []):
        on_result(task, _limited_task(task, None, task_timeout))
    for key, group in groups.items():
        trained = train_job(jobs[key])
        on_trained(jobs[key], trained)
        if trained["status"] != "done":
            _failed_training(trained, group, on_result)
            continue
        for task in group:
            on_result(task, _limited_task(task, trained["blob"], task_timeout))


# -- a pool of local processes ----------------------------------------------------------------


def _exit_with(sweep_pid: int) -> None:
    """End this worker when the sweep's process ends, even by SIGKILL and even mid-task. The
    forkserver it was forked from stays up while any of its children lives, so the worker has to
    see the sweep go itself: a thread waits on a pidfd of the sweep (Linux), else polls it."""

    def watch() -> None:
        try:
            fd = os.pidfd_open(sweep_pid)
        except (AttributeError, OSError):  # no pidfd here, or the sweep is gone already
            while True:
                try:
                    os.kill(sweep_pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:  # alive, another user's
                    pass
                time.sleep(1.0)
        else:
            select.select([fd], [], [])
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-the-sweep", daemon=True).start()


def _worker(conn: Connection, sweep_pid: int) -> None:
    """A worker process: run the calls sent down ``conn`` one at a time, send back the results."""
    _exit_with(sweep_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the sweep's to handle: it stops us
    sweep.IN_WORKER = True
    use_one_blas_thread()  # each worker has a core: OpenBLAS's own threads would spin on the others
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):  # the sweep is gone
            return
        try:
            reply: tuple[str, Any] = ("ok", fn(*args))
        except BaseException as exc:  # run_task and train_job record theirs: this is a bug's
            reply = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except (OSError, ValueError):
            return
        except Exception as exc:  # the result does not pickle
            conn.send(("error", f"the result could not be sent back: {type(exc).__name__}: {exc}"))


@dataclass
class _Slot:
    """A worker process and what it runs."""

    process: Any
    conn: Connection
    work: tuple[str, Any] | None = None  # (kind, item)
    started: float = 0.0
    limit: float | None = None


class WorkerPool:
    """Worker processes that each run one call at a time, so that the pool knows which task a
    worker runs: a task past its time limit is stopped by killing its worker, and a worker that
    dies takes down its own task alone; either way the worker is replaced.

    ``concurrent.futures`` cannot do that: it breaks the whole pool when one worker dies and
    cannot stop a running call.
    """

    def __init__(self, workers: int):
        # forkserver: workers fork from a clean server that has imported the harness once (fast
        # start, and no fork of this process's threads, e.g. the progress bar's).
        self.ctx = multiprocessing.get_context("forkserver")
        self.ctx.set_forkserver_preload(["benchmarks.sweep", *PRELOAD])
        self.size = workers
        self.slots: list[_Slot] = []

    def _start(self) -> _Slot:
        here, there = self.ctx.Pipe()
        process = self.ctx.Process(target=_worker, args=(there, os.getpid()), daemon=True, name="fdd-bench-worker")
        process.start()
        there.close()
        slot = _Slot(process, here)
        self.slots.append(slot)
        return slot

    def _retire(self, slot: _Slot) -> None:
        self.slots.remove(slot)
        with contextlib.suppress(OSError):
            slot.conn.close()
        if slot.process.is_alive():
            slot.process.kill()
        slot.process.join()

    def run(self, queue: deque, limit: Callable[[str], float | None]) -> Iterator[tuple[str, Any, Any, str | None]]:
        """Run ``(kind, item, fn, args)`` entries of ``queue`` (which may grow while this runs);
        yield ``(kind, item, result, None)`` as each finishes, or ``(kind, item, None, error)``
        for one that timed out or whose worker died."""
        while True:
            while queue:
                idle = [s for s in self.slots if s.work is None]
                if not idle and len(self.slots) >= self.size:
                    break
                slot = idle[0] if idle else self._start()
                entry = queue.popleft()
                kind, item, fn, args = entry
                try:
                    if not slot.process.is_alive():
                        raise BrokenPipeError
                    slot.conn.send((fn, args))
                except (BrokenPipeError, ConnectionResetError):  # it died idle: another takes the call
                    self._retire(slot)
                    if not idle:
                        raise RuntimeError("a new worker process died before its first call") from None
                    queue.appendleft(entry)
                    continue
                slot.work, slot.started, slot.limit = (kind, item), time.monotonic(), limit(kind)
            busy = [s for s in self.slots if s.work is not None]
            if not busy:
                return
            deadlines = [s.started + s.limit for s in busy if s.limit is not None]
            timeout = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            ready = set(wait([s.conn for s in busy] + [s.process.sentinel for s in busy], timeout))
            now = time.monotonic()
            for slot in busy:
                kind, item = slot.work
                seconds = now - slot.started
                if slot.conn in ready:
                    try:
                        status, value = slot.conn.recv()
                    except (EOFError, OSError):  # died while it answered: its sentinel tells
                        status, value = "dead", None
                    if status != "dead":
                        slot.work = None
                        yield (kind, item, value, None) if status == "ok" else (kind, item, None, value)
                        continue
                if slot.conn in ready or slot.process.sentinel in ready:
                    slot.process.join()
                    code = slot.process.exitcode
                    self._retire(slot)
                    how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                    yield kind, item, None, f"the worker died ({how}) after {seconds:.1f} s"
                elif slot.limit is not None and seconds >= slot.limit:
                    self._retire(slot)
                    yield kind, item, None, _timed_out(slot.limit)

    def close(self) -> None:
        """Stop every worker now (what they would still finish would not be stored)."""
        for slot in list(self.slots):
            self._retire(slot)


def run_process(
    jobs: dict[str, TrainJob],
    tasks: Sequence[Task],
    on_result: OnResult,
    on_trained: OnTrained,
    workers: int,
    task_timeout: float | None = None,
) -> None:
    groups = _by_key(tasks)
    queue: deque = deque()
    for key in groups:
        if key is not None:
            queue.append(("train", key, train_job, (jobs[key],)))
    for task in groups.get(None, []):
        queue.append(("task", task, run_task, (task, None)))
    pool = WorkerPool(workers)
    try:
        for kind, item, result, error in pool.run(queue, lambda kind: task_timeout if kind == "task" else None):
            if kind == "task":
                on_result(item, result if error is None else _failed(error, 0.0))
                continue
            trained = result if error is None else {"status": "failed", "error": f"training failed: {error}"}
            on_trained(jobs[item], trained)
            if trained["status"] != "done":
                _failed_training(trained, groups[item], on_result)
                continue
            queue.extend(("task", task, run_task, (task, trained["blob"])) for task in groups[item])
    finally:
        pool.close()


# -- Ray --------------------------------------------------------------------------------------


def _ray_task(task: Task, blob: Any) -> dict[str, Any]:
    sweep.IN_WORKER = True
    use_one_blas_thread()  # a Ray task has one CPU
    return run_task(task, blob)


def _ray_train(job: TrainJob) -> dict[str, Any]:
    sweep.IN_WORKER = True
    use_one_blas_thread()
    return train_job(job)


def run_ray(
    jobs: dict[str, TrainJob],
    tasks: Sequence[Task],
    on_result: OnResult,
    on_trained: OnTrained,
    workers: int,
    address: str | None = None,
    task_timeout: float | None = None,
) -> None:
    try:
        import ray
        from ray.exceptions import RayError
    except ImportError:
        raise ValueError('--backend ray needs Ray: pip install "fdd-bench[ray]"') from None
    address = address or os.environ.get("RAY_ADDRESS")
    # A local Ray sized to --workers, or the cluster at `address` (its own size).
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    ray.init(address=address, **({} if address else {"num_cpus": workers}), **options)
    try:
        # No retries: a task that kills its worker is that task's failure, as on the other backends.
        train_remote = ray.remote(max_retries=0)(_ray_train)
        task_remote = ray.remote(max_retries=0)(_ray_task)
        # With a time limit, no more tasks in flight than CPUs: a task's clock starts when it is sent.
        cpus = int(ray.cluster_resources().get("CPU", workers)) if task_timeout is not None else math.inf
        groups = _by_key(tasks)
        pending: dict[Any, tuple[str, Any, float]] = {}
        waiting: deque = deque()
        for key in groups:
            if key is not None:
                pending[train_remote.remote(jobs[key])] = ("train", key, time.monotonic())
        waiting.extend((task, None) for task in groups.get(None, []))
        while pending or waiting:
            while waiting and sum(k == "task" for k, _, _ in pending.values()) < cpus:
                task, blob = waiting.popleft()
                pending[task_remote.remote(task, blob)] = ("task", task, time.monotonic())
            starts = [t for k, _, t in pending.values() if k == "task"]
            timeout = (
                None if task_timeout is None or not starts else max(0.0, min(starts) + task_timeout - time.monotonic())
            )
            done, _ = ray.wait(list(pending), num_returns=1, timeout=timeout)
            if not done:
                for ref, (kind, item, start) in list(pending.items()):
                    if kind == "task" and time.monotonic() - start >= task_timeout:
                        ray.cancel(ref, force=True)
                        del pending[ref]
                        on_result(item, _failed(_timed_out(task_timeout), task_timeout))
                continue
            for ref in done:
                kind, item, start = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayError as exc:  # the worker died (or Ray lost the task)
                    text = " ".join(str(exc).split())[:300]
                    result = {"status": "failed", "error": f"the worker died: {type(exc).__name__}: {text}"}
                    result["task_seconds"] = time.monotonic() - start
                if kind == "task":
                    on_result(item, result)
                    continue
                on_trained(jobs[item], result)
                if result["status"] != "done":
                    _failed_training(result, groups[item], on_result)
                    continue
                blob = ray.put(result["blob"])  # shipped to each node once, not once per task
                waiting.extend((task, blob) for task in groups[item])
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
    task_timeout: float | None = None,
) -> None:
    """Run ``tasks`` (with the ``jobs`` they need) on ``backend``, reporting each result as it
    finishes; ``task_timeout``: seconds a task may run before it is stopped (a failure)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if task_timeout is not None and not 0 < task_timeout < math.inf:
        raise ValueError(f"task_timeout must be a positive number of seconds, got {task_timeout!r}")
    on_trained = on_trained or (lambda job, result: None)
    if backend == "serial":
        run_serial(jobs, tasks, on_result, on_trained, task_timeout)
    elif backend == "process":
        run_process(jobs, tasks, on_result, on_trained, workers, task_timeout)
    else:
        run_ray(jobs, tasks, on_result, on_trained, workers, ray_address, task_timeout)
