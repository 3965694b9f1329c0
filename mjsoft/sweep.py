"""Many episodes in parallel: a spawn-safe process pool on this machine, or Ray tasks on a cluster.

    jobs = [Job("plane", c, "kinematic", seed) for seed in range(20) for c in ("mfi", "apf")]
    results = run_sweep(jobs, workers="auto")          # metrics dicts, in job order

A job is a small picklable description; ``episode_fn`` (default :func:`run_job`) is a module-level
function that runs one job and returns a picklable result. Every worker keeps the models it built
in a per-process cache (:func:`worker_cache`), so a worker builds each (task, plant, links) model
once and reuses it across seeds: an episode on a reused environment gives bit-identical metrics to
one on a fresh environment (``run_episode`` reseeds the task and resets the physics), so the
results do not depend on which worker ran which seed. Only ``controller_us_per_step`` (a timing)
differs from run to run.

A pool of N is this process and N - 1 spawned workers: the caller runs episodes too, from the first
moment, while the others start. Workers start with the ``spawn`` method, never ``fork``: a forked
child would inherit MuJoCo's GL context and the parent's threads (tqdm's monitor, Ray's). Workers
ignore SIGINT; the parent owns Ctrl-C and SIGTERM, stops every worker at once and raises
:class:`SweepInterrupted` with the episodes finished so far. A job that raises stops the sweep the
same way, with :class:`SweepError`, one line naming the job.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import json
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from typing import Any

from mjsoft.errors import MjsoftError

EXECUTORS = ("process", "ray")
_DIED = "a worker process died (killed, or a crash in native code)"
_CACHE: dict = {}
_CACHE_SIZE = 8        # models kept per process (a sweep over more tasks rebuilds the oldest)


@dataclasses.dataclass(frozen=True)
class Job:
    """One episode: a shipped task name, a task TOML path, a task dict (the TOML's tables) or a
    :class:`mjsoft.tasks.TaskSpec`, the controller ("mfi" | "apf"), the plant (None: the task's), the
    seed, and options: ``duration`` (s, overrides the task's), ``links_per_segment``, ``out`` (folder
    for the record; on a cluster a folder every node shares; None or absent: no record), ``log``
    (the record's level, :data:`mjsoft.episode.LOG_LEVELS`; default "full"), ``name`` (the record
    folder's name; default :func:`mjsoft.episode.record_name`: task, controller, plant, seed, time)."""

    task: Any
    controller: str = "mfi"
    plant: str | None = None
    seed: int = 0
    options: dict = dataclasses.field(default_factory=dict)

    def __str__(self) -> str:
        name = self.task.get("name", "task dict") if isinstance(self.task, dict) else getattr(self.task, "name",
                                                                                                 self.task)
        return f"{name} {self.controller} plant={self.plant or 'task'} seed={self.seed}"


class SweepInterrupted(Exception):
    """Ctrl-C or SIGTERM stopped the sweep. ``done``: [(job index, result)] of the finished
    episodes in job order; ``results``: their results; ``signal``: the signal's name."""

    def __init__(self, done: list, total: int, signame: str):
        self.done, self.total, self.signal = done, total, signame
        self.results = [r for _, r in done]
        super().__init__(f"sweep interrupted ({signame}): {len(done)} of {total} episodes finished")


class SweepError(MjsoftError):
    """A job raised: one line naming the job and the error. ``done`` as in :class:`SweepInterrupted`;
    ``details``: the worker's traceback text."""

    def __init__(self, reason: str, done: list, details: str = ""):
        super().__init__(reason)
        self.done, self.details = done, details
        self.results = [r for _, r in done]


# --- worker side ---------------------------------------------------------------------------------
def worker_cache(key, build):
    """``build()`` once per process per hashable ``key``, then the same object (a model, an environment)."""
    if key in _CACHE:
        _CACHE[key] = _CACHE.pop(key)           # most recently used last
        return _CACHE[key]
    value = build()
    _CACHE[key] = value
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    return value


def cache_key(task) -> str:
    """A stable key for a task (name, path, dict or object) within one sweep: a path, JSON or a digest."""
    if isinstance(task, dict):
        return json.dumps(task, sort_keys=True, default=str)
    return str(task) if isinstance(task, (str, os.PathLike)) else hashlib.sha1(pickle.dumps(task)).hexdigest()


def _build(job: Job):
    from mjsoft import suite, tasks

    task = job.task if isinstance(job.task, tasks.TaskSpec) else \
        tasks.task_from_dict(job.task) if isinstance(job.task, dict) else tasks.load_task(job.task)
    task = task.with_plant(job.plant)
    if job.options.get("duration") is not None:
        task = dataclasses.replace(task, duration=float(job.options["duration"]))
    return task, suite.make_environment(task, random=0, links_per_segment=job.options.get("links_per_segment"))


def run_job(job: Job) -> dict:
    """Run one :class:`Job` on this process's cached environment; its metrics, with ``record`` (the
    record folder, or None)."""
    from mjsoft import episode

    key = (cache_key(job.task), job.plant, job.options.get("duration"), job.options.get("links_per_segment"))
    task, env = worker_cache(key, lambda: _build(job))
    name = job.options.get("name") or episode.record_name(task.name, job.controller, task.plant, job.seed)
    m, path = episode.run_episode(task, job.controller, seed=job.seed, env=env, out_dir=job.options.get("out"),
                                  name=name, log=job.options.get("log", "full"))
    return {**m, "record": None if path is None else str(path)}


def _call(episode_fn, index: int, job):
    """Run one job where a worker runs it; an exception comes back as (False, one line, traceback)."""
    try:
        return index, True, episode_fn(job)
    except Exception as err:  # any failure of a job is reported with the job
        line = str(err) if isinstance(err, MjsoftError) else f"{type(err).__name__}: {err}"
        return index, False, (line, traceback.format_exc())


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the parent decides, the workers carry on until stopped.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


# --- parent side ---------------------------------------------------------------------------------
class _Stop(KeyboardInterrupt):
    """SIGINT or SIGTERM in the parent. A KeyboardInterrupt: no ``except Exception`` swallows it, and
    Ray's blocking calls, which check signals themselves, pass it on as one."""


@contextlib.contextmanager
def _signals_stop():
    """Inside the block SIGINT and SIGTERM raise _Stop; yields a dict that gets the signal's name
    (main thread only: elsewhere Python keeps the handlers)."""
    caught: dict = {}
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def stop(signum, frame):
        caught["name"] = signal.Signals(signum).name
        raise _Stop(caught["name"])

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def resolve_workers(workers, n_jobs: int) -> int:
    """``"auto"`` = the cores this process may use; an int >= 1; never more than the jobs."""
    if workers == "auto":
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    elif isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1:
        n = workers
    else:
        raise MjsoftError(f"must be a positive integer or 'auto', got {workers!r}", key="workers")
    return max(1, min(n, n_jobs))


def run_sweep(jobs, episode_fn=run_job, *, workers=None, executor: str = "process", address: str | None = None,
              progress: bool = True, desc: str = "sweep") -> list:
    """Run every job with ``episode_fn`` and return the results in job order.

    Args:
        jobs: picklable job descriptions (usually :class:`Job`). episode_fn: a module-level function
            ``job -> result`` (picklable by reference; it may use :func:`worker_cache`).
        workers: 1 (this process, no pool; the default), N (this process and N - 1 spawned workers), or
            "auto" (every core); with Ray, the most
            tasks in flight (None or "auto", the default: as many as the cluster schedules).
        executor: "process" | "ray".
        address: the Ray cluster (``ray.init(address=...)``; None: a running ``ray.init`` or a local one).
        progress: one tqdm bar on stderr for the whole sweep. desc: its label.
    Raises:
        SweepInterrupted: SIGINT/SIGTERM; every worker is stopped, the finished results are kept on it.
        SweepError: a job raised (the other workers are stopped); one line naming the job.
    """
    from tqdm import tqdm

    jobs = list(jobs)
    if executor not in EXECUTORS:
        raise MjsoftError(f"must be one of {', '.join(EXECUTORS)}, got {executor!r}", key="executor")
    if workers is None or (workers == "auto" and executor == "ray"):
        n = None if executor == "ray" else 1
    else:
        n = resolve_workers(workers, max(len(jobs), 1))
    results: dict[int, Any] = {}
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress, file=sys.stderr)

    def done() -> list:
        return sorted(results.items())

    def on_result(item) -> None:
        index, ok, value = item
        if not ok:
            raise SweepError(f"job {index} ({jobs[index]}): {value[0]}", done(), value[1])
        results[index] = value
        bar.set_postfix_str(str(jobs[index]), refresh=False)
        bar.update()

    caught: dict = {}
    with contextlib.ExitStack() as stack:
        # Ray first: ray.init sets its own SIGTERM handler, which the sweep's then replaces.
        ray = stack.enter_context(_ray_session(address)) if executor == "ray" else None
        stack.callback(bar.close)
        try:
            with _signals_stop() as caught:
                if ray is not None:
                    _run_ray(ray, jobs, episode_fn, n, on_result)
                elif n == 1:
                    for i, job in enumerate(jobs):
                        on_result(_call(episode_fn, i, job))
                else:
                    _run_pool(jobs, episode_fn, n, on_result)
        except KeyboardInterrupt:
            raise SweepInterrupted(done(), len(jobs), caught.get("name", "SIGINT")) from None
    return [results[i] for i in range(len(jobs))]


def _main_unneeded(sent) -> bool:
    """Whether spawned workers may skip re-running the parent's ``__main__`` script (multiprocessing runs it
    in each spawned child so that what it defines can be unpickled there): a script run by path whose
    definitions nothing ``sent`` refers to. The ``mjsoft`` command's script imports every command module
    (plots, rendering): seconds of a worker's start-up for nothing it runs."""
    main = sys.modules.get("__main__")
    return getattr(main, "__file__", None) is not None and getattr(main, "__spec__", None) is None and \
        not any(b"__main__" in pickle.dumps(x) for x in sent)


@contextlib.contextmanager
def _main_left_out(hide: bool):
    """While workers spawn inside the block: ``__main__`` without its ``__file__`` where ``hide``."""
    main = sys.modules.get("__main__")
    if not hide:
        yield
        return
    path = main.__file__
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


def _run_pool(jobs, episode_fn, n: int, on_result) -> None:
    """n - 1 spawned workers and this process, which runs jobs too: no start-up of its own, and it works
    while the others start (their imports and first model builds). Each worker has up to two jobs queued,
    so it never waits for this process to finish an episode before it gets its next one; the last job is
    always this process's, so that it does not sit idle at the end while a worker has one queued."""
    ctx = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(max_workers=n - 1, mp_context=ctx, initializer=_worker_init)
    hide = _main_unneeded([episode_fn, *jobs])
    waiting = collections.deque(enumerate(jobs))
    clean, pending = False, {}

    def collect(timeout: float) -> None:
        finished, _ = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        for f in sorted(finished, key=pending.get):
            i = pending.pop(f)
            try:
                item = f.result()
            except cf.process.BrokenProcessPool:
                item = (i, False, (_DIED, ""))
            on_result(item)

    try:
        while waiting or pending:
            collect(0.0 if waiting or not pending else 0.5)
            with _main_left_out(hide):        # the workers start at the first submits
                # The next job is this process's own: at the end of the list a job queued behind a
                # running one would leave this process idle while a worker still had two to run.
                while len(waiting) > 1 and len(pending) < 2 * (n - 1):
                    i, job = waiting.popleft()
                    try:
                        pending[pool.submit(_call, episode_fn, i, job)] = i
                    except cf.process.BrokenProcessPool:
                        on_result((i, False, (_DIED, "")))
            if waiting:
                on_result(_call(episode_fn, *waiting.popleft()))
        clean = True
    except KeyboardInterrupt:    # keep the episodes that finished while the stop came
        for f in sorted((f for f in pending if f.done() and not f.cancelled() and not f.exception()), key=pending.get):
            if f.result()[1]:
                on_result(f.result())
        raise
    finally:
        if clean:
            pool.shutdown(wait=True)
        else:
            _stop_pool(pool)


def _stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop every worker now (a running episode is not waited for) and reap them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 5.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


@contextlib.contextmanager
def _ray_session(address: str | None):
    """The running Ray session, or one connected to ``address`` (None: a local Ray) for the block."""
    try:
        import ray
    except ModuleNotFoundError:
        raise MjsoftError("needs Ray: pip install 'mjsoft[ray]'", key="executor") from None
    if ray.is_initialized():
        yield ray
        return
    term = signal.getsignal(signal.SIGTERM)
    ray.init(address=address, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, term)


def _run_ray(ray, jobs, episode_fn, n: int | None, on_result) -> None:
    remote = ray.remote(num_cpus=1, max_retries=0)(_call)
    waiting = list(enumerate(jobs))
    flying: list = []
    try:
        while waiting or flying:
            while waiting and (n is None or len(flying) < n):
                i, job = waiting.pop(0)
                flying.append(remote.remote(episode_fn, i, job))
            ready, flying = ray.wait(flying, num_returns=1, timeout=0.5)
            for ref in ready:
                on_result(ray.get(ref))
    finally:
        for ref in flying:
            ray.cancel(ref, force=True)
