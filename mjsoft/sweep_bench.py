"""``mjsoft bench sweep``: episodes per second with 1 ... N workers of :func:`mjsoft.sweep.run_sweep` and the
scaling efficiency."""

from __future__ import annotations

import os
import sys
import time

from mjsoft.sweep import _CACHE, Job, resolve_workers, run_job, run_sweep


def _cpu_s() -> float:
    """CPU seconds of this process and its reaped children (the pool's workers, once shut down)."""
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def _timed_job(job: Job) -> tuple[float, float]:
    """:func:`run_job` with its wall-clock start and end (``time.time``: one clock for all processes here)."""
    t0 = time.time()
    run_job(job)
    return t0, time.time()


def bench_sweep(max_workers: int | None = None, *, plants=("kinematic", "length"), task: str = "plane",
                episodes: int | None = None, duration: float = 10.0, controller: str = "mfi",
                links_per_segment: int | None = None, out=sys.stdout) -> list[dict]:
    """Episodes per second with 1 ... N workers (N: the cores) and the scaling efficiency
    eps(N) / (N eps(1)); prints a table and returns its rows.

    ``eps``: one whole sweep as a user runs it, cold (the workers' start, spawn and imports, and
    their model builds are inside; workers=1 runs in this process on an empty cache). ``eps_running``:
    the same episodes over the span from the first episode's start to the last one's end (the
    workers' start left out). Jobs: ``episodes`` seeds (default 8 per worker of the largest pool) of
    ``task``, ``duration`` s each; ``links_per_segment`` for the dynamic plants (None: the model's).
    """
    n_max = resolve_workers(max_workers or "auto", 1 << 30)
    n_ep = episodes or 8 * n_max
    rows = []
    for plant in plants:
        links = None if plant == "kinematic" else links_per_segment
        jobs = [Job(task, controller, plant, seed, {"duration": duration, "links_per_segment": links})
                for seed in range(n_ep)]
        for n in range(1, n_max + 1):
            _CACHE.clear()
            c0, t0 = _cpu_s(), time.perf_counter()
            spans = run_sweep(jobs, _timed_job, workers=n, progress=False)
            seconds, cpu = time.perf_counter() - t0, _cpu_s() - c0
            running = max(b for _, b in spans) - min(a for a, _ in spans)
            rows.append({"task": task, "plant": plant, "workers": n, "episodes": n_ep, "seconds": seconds,
                         "eps": n_ep / seconds, "eps_running": n_ep / running, "cpu_s_per_episode": cpu / n_ep})
            one = rows[-n]                                    # this plant's workers=1 row
            rows[-1]["speedup"] = rows[-1]["eps"] / one["eps"]
            rows[-1]["cpu_ratio"] = one["cpu_s_per_episode"] / rows[-1]["cpu_s_per_episode"]
            for k in ("eps", "eps_running"):
                rows[-1][f"efficiency_{k}"] = rows[-1][k] / (n * one[k])
    print(f"mjsoft bench sweep  ({task}, {controller.upper()}, {duration:g} s episodes, {n_ep} per sweep, spawn "
          f"pool; links per segment: {links_per_segment or 'default'}; {os.cpu_count()} cores here)", file=out)
    print(f"{'':18}{'whole sweep, cold':^42}{'episodes running':^23}{'CPU per episode':^19}", file=out)
    print(f"{'plant':11}{'workers':>7}{'seconds':>10}{'episodes/s':>12}{'speed-up':>9}{'efficiency':>11}"
          f"{'episodes/s':>12}{'efficiency':>11}{'seconds':>9}{'1 / N':>8}", file=out)
    for r in rows:
        print(f"{r['plant']:11}{r['workers']:>7}{r['seconds']:>10.2f}{r['eps']:>12.2f}"
              f"{r['speedup']:>8.2f}x{r['efficiency_eps']:>11.2f}{r['eps_running']:>12.2f}"
              f"{r['efficiency_eps_running']:>11.2f}{r['cpu_s_per_episode']:>9.3f}{r['cpu_ratio']:>8.2f}", file=out)
    print("efficiency = eps(N) / (N eps(1)); target >= 0.8 up to the core count. CPU 1 / N: the CPU one episode "
          "costs with 1 worker over with N (start-up included), about the efficiency on N free cores",
          file=out)
    return rows
