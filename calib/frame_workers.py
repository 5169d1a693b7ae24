"""Stage 2 (deskew, network, PnP) on several frames at once: one task per forked worker process
(TaskPool, also what runs the refinement's independent solves).

The network's layers are small. With two torch threads one process kept ~1.8 of 2 cores busy, much of
it spinning at OpenMP barriers; on a machine with anything else running it collapsed (20 frames: 49 s
with 2 threads, 18 s with 1). One single-threaded process per core, each on its own frame, keeps the
cores on useful work, and the deskewing and PnP (single-threaded numpy and OpenCV) run in parallel too.

An estimator may run on workers only if it says so (``parallel_safe``): its answer must depend on its
inputs alone, not on what it was asked before (CrossI2PEstimator seeds its sampling per call). Each
frame's random subsets are seeded by its index, so the run's answer does not depend on the number of
workers; tests/test_pipeline.py holds one and two workers to the same answer.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections import deque
from contextlib import contextmanager

import numpy as np

MAX_WORKERS = 8  # processes; the parent decodes the log alone, so more would wait on it (measured on 2 cores only)
TASK_TIMEOUT_S = 600.0  # a frame takes about a second; a worker silent this long has died (e.g. out of memory)

# The functions forked workers run, by name (set before the fork; never pickled)
_FUNCTIONS: dict = {}


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """A frame's own random stream (its point subsets): the same whichever worker, and in whatever order."""
    return np.random.default_rng([seed, index])


def process_count(requested: int) -> int:
    """Worker processes: ``requested`` (0: one per available core, up to MAX_WORKERS); 1 without fork."""
    if sys.platform != "linux":
        return 1
    return requested if requested > 0 else min(len(os.sched_getaffinity(0)), MAX_WORKERS)


def worker_count(requested: int, estimator) -> int:
    """Processes for stage 2: process_count, or 1 where the estimator is not parallel-safe or runs on a GPU."""
    if not getattr(estimator, "parallel_safe", False) or getattr(estimator, "device", "cpu") != "cpu":
        return 1
    return process_count(requested)


@contextmanager
def _one_torch_thread():
    """In-process tasks use one torch thread too, so their floating point matches the workers' (where
    workers exist: on Linux; elsewhere torch keeps its threads)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def wait_for(result):
    """A worker's answer, or one clear error where the worker died instead of hanging the run."""
    from calib.errors import PipelineError

    try:
        return result.get(timeout=TASK_TIMEOUT_S)
    except multiprocessing.TimeoutError:
        raise PipelineError(f"a worker process gave no answer in {TASK_TIMEOUT_S:.0f} s (killed, e.g. out of "
                            "memory?); rerun with fewer frames (--max-frames) or with `workers: 1` in --config") from None


def _init_worker() -> None:
    torch = sys.modules.get("torch")  # a worker that never runs the network need not import it
    if torch is not None:
        torch.set_num_threads(1)


def _call(name: str, args: tuple):
    return _FUNCTIONS[name](*args)


class TaskPool:
    """Ordered results of named functions over tasks, on forked workers (or in this process for 1).

    ``submit(name, *args)`` queues a task; ``collect(keep)`` returns the results of the oldest tasks, in
    submission order, until at most ``keep`` are still in flight (bounded memory over a long log);
    ``map(name, tasks)`` does both for a batch.
    """

    def __init__(self, functions: dict, workers: int, torch_threads_one: bool = sys.platform == "linux") -> None:
        self.functions, self.workers, self.torch_threads_one = functions, workers, torch_threads_one
        self._pool, self._queue, self._inline = None, deque(), None

    def __enter__(self) -> TaskPool:
        global _FUNCTIONS
        if self.workers > 1:
            from calib._jit import initialise
            from calib._threads import one_thread_libraries

            one_thread_libraries()  # before the fork: a worker must not inherit OpenCV's or BLAS' pools
            initialise()  # numba's one-time set-up, once here rather than in every worker
            _FUNCTIONS = self.functions
            self._pool = multiprocessing.get_context("fork").Pool(self.workers, initializer=_init_worker)
        elif self.torch_threads_one:
            self._inline = _one_torch_thread()
            self._inline.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        global _FUNCTIONS
        if self._pool is not None:
            self._pool.terminate() if exc[0] is not None else self._pool.close()
            self._pool.join()
            _FUNCTIONS = {}
        if self._inline is not None:
            self._inline.__exit__(*exc)

    def submit(self, name: str, *args) -> None:
        if self._pool is None:
            self._queue.append(self.functions[name](*args))
        else:
            self._queue.append(self._pool.apply_async(_call, (name, args)))

    def collect(self, keep: int = 0) -> list:
        out = []
        while len(self._queue) > keep:
            item = self._queue.popleft()
            out.append(item if self._pool is None else wait_for(item))
        return out

    def map(self, name: str, tasks: list[tuple]) -> list:
        assert not self._queue, "map() on a pool with tasks in flight"
        for args in tasks:
            self.submit(name, *args)
        return self.collect()


def run_tasks(tasks: list, workers: int = 0) -> list:
    """task() for every zero-argument callable, answers in order: on forked worker processes where there
    are several tasks and cores (they reach the workers by the fork, copy-on-write, never pickled; only their
    answers are), in this process otherwise. process_count(workers) processes at most."""
    n = min(len(tasks), process_count(workers))
    with TaskPool({"task": lambda i: tasks[i]()}, n, torch_threads_one=False) as pool:
        return pool.map("task", [(i,) for i in range(len(tasks))])


def map_threads(fn, items: list, workers: int = 0) -> list:
    """fn(item) for every item, answers in order, on up to process_count(workers) threads: for compiled
    work that releases the GIL (numba's nogil kernels), where forking would cost more than the work."""
    from concurrent.futures import ThreadPoolExecutor

    n = min(len(items), process_count(workers))
    if n <= 1:
        return [fn(item) for item in items]
    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(fn, items))
