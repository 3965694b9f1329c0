"""Benchmark statistics: success with its Wilson interval, failure classes, per family and controller.

The statistics are numpy (matplotlib only in :func:`plot`). Their input is a list of per-episode dicts,
one per (family, seed, controller, plant): the metrics of :func:`mjsoft.episode.run_episode` with
``family`` added, and optionally the tip's trajectory for the failure classes (:func:`classify`);
:func:`run_scene`, a sweep's per-episode function (:mod:`mjsoft.sweep`), makes them.

Success = the goal reached with no contact (``status == "reached"``: a contact makes the episode's
status "collision" even when the tip arrives). Every other episode gets one failure class, in this
order of precedence:

* ``diverged``: the physics diverged (status "diverged").
* ``contact``: a link touched an obstacle (``collisions > 0``).
* ``stall``: not reached; over the last :data:`WINDOW` s the tip's mean speed is below
  :data:`STALL_SPEED` while it is farther than :data:`FAR` from the goal.
* ``wander``: not reached; over the last WINDOW s the tip still moves (mean speed >= STALL_SPEED)
  but its goal distance shrank by less than :data:`PROGRESS` (circling, chattering, sliding on a face).
* ``timeout``: everything else that ran out of time: still closing in on the goal (the distance
  shrank by PROGRESS or more in the last WINDOW s), or creeping within FAR of it, or no trajectory
  given to tell.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import pathlib
from typing import Any

import numpy as np

from mjsoft.errors import MjsoftError

FAILURES = ("contact", "stall", "wander", "timeout", "diverged")
WINDOW = 5.0          # s, the end of the episode that the stall and wander classes look at
STALL_SPEED = 0.001   # m/s, mean tip speed below which the tip counts as stopped (1/20 of MFI's v_d)
FAR = 0.01            # m, a stopped tip farther than this from the goal is a stall
PROGRESS = 0.01       # m, goal distance the tip must gain in the last WINDOW s to count as still arriving


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate k/n (95 % for z = 1.96); (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # the bounds are 0 at k = 0 and 1 at k = n exactly (rounding would put them a hair inside)
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def success(ep: dict) -> bool:
    """Reached with no contact."""
    return ep["status"] == "reached" and not ep.get("collisions", 0)


def classify(ep: dict) -> str | None:
    """None for a success, else one of FAILURES (definitions in the module docstring).

    Reads ``status`` and ``collisions`` and, for stall and wander, ``tip`` ((T, 3) tip positions, m),
    ``time`` ((T,) s) and ``goal`` ((3,) m) when present (at least the last WINDOW s of the episode).
    """
    if ep["status"] == "diverged":
        return "diverged"
    if ep.get("collisions", 0) or ep["status"] == "collision":
        return "contact"
    if success(ep):
        return None
    if ep.get("tip") is None or ep.get("time") is None or ep.get("goal") is None:
        return "timeout"
    tip, t = np.asarray(ep["tip"], float), np.asarray(ep["time"], float)
    last = t >= t[-1] - WINDOW
    tail, span = tip[last], t[last][-1] - t[last][0]
    if len(tail) < 2 or span <= 0:
        return "timeout"
    speed = np.linalg.norm(np.diff(tail, axis=0), axis=1).sum() / span
    to_goal = np.linalg.norm(tail - np.asarray(ep["goal"], float), axis=1)
    if speed < STALL_SPEED:
        return "stall" if to_goal[-1] > FAR else "timeout"
    return "wander" if to_goal[0] - to_goal[-1] < PROGRESS else "timeout"


class TipTrail:
    """An observer for :func:`mjsoft.episode.run_episode` (``observers=(trail,)``) that keeps what
    :func:`classify` needs
    without the per-step log: the first tip position and the last ``window`` s of them.

    ``fields(goal)`` gives the result keys ``tip``, ``time``, ``goal`` and ``straight_line_m``.
    """

    def __init__(self, control_dt: float, window: float = WINDOW):
        self.first = None
        self._rows: collections.deque = collections.deque(maxlen=int(round(window / control_dt)) + 2)

    def on_reset(self, ts, physics) -> None:
        self.first = None
        self._rows.clear()
        self.on_step(ts, physics, None)

    def on_step(self, ts, physics, action) -> None:
        tip = np.array(physics.tip_position(), dtype=float)
        if self.first is None:
            self.first = tip
        self._rows.append((float(physics.data.time), tip))

    def fields(self, goal) -> dict:
        goal = [float(g) for g in goal]
        return {"time": [t for t, _ in self._rows], "tip": [p.tolist() for _, p in self._rows], "goal": goal,
                "straight_line_m": float(np.linalg.norm(self.first - goal))}


def _straight(ep: dict) -> float | None:
    if ep.get("straight_line_m") is not None:
        return float(ep["straight_line_m"])
    if ep.get("tip") is not None and ep.get("goal") is not None:
        return float(np.linalg.norm(np.asarray(ep["tip"][0], float) - np.asarray(ep["goal"], float)))
    return None


def _median(xs) -> float | None:
    return float(np.median(xs)) if len(xs) else None


def aggregate(results: list[dict]) -> list[dict]:
    """One row per (family, controller, plant), in first-seen order.

    Each result: {family, seed, controller, plant, status, collisions, time_to_goal_s, path_length_m,
    min_clearance_m, ...} (run_episode's metrics), with ``straight_line_m`` (start tip to goal, m) or
    ``tip``/``goal`` for the path ratio and ``tip``/``time``/``goal`` for the failure classes.

    Row keys: family, controller, plant, n, seeds, success, success_rate, ci_low, ci_high (Wilson 95 %),
    failures {class: count}, failed [[seed, class], ...] (to re-run one), median_time_to_goal_s (successes),
    median_path_ratio (path length over the
    straight-line distance, successes), min_clearance_m (smallest over all episodes; None without obstacles).
    Where every episode of a group carries ``speed_ratio`` and ``head_on`` (moving draws), rows for the
    :data:`MOTION_SUBSETS` follow it, their family "<family> <subset>" and ``subset_of`` the family.
    """
    groups: dict[tuple, list[dict]] = {}
    for ep in results:
        groups.setdefault((str(ep["family"]), ep["controller"], ep["plant"]), []).append(ep)
    rows = []
    for (family, controller, plant), eps in groups.items():
        rows.append(_row(family, controller, plant, eps))
        if all("speed_ratio" in e for e in eps):
            for label, keep in MOTION_SUBSETS:
                sub = [e for e in eps if keep(e)]
                if sub:
                    rows.append({**_row(f"{family} {label}", controller, plant, sub), "subset_of": family})
    return rows


# Moving draws reported by how their obstacles move (mjsoft.scenes.motion_summary): the target is on
# crossing obstacles at up to half the tip's speed; head-on and faster ones are reported beside it.
MOTION_SUBSETS = (
    ("crossing<=0.5x", lambda e: not e["head_on"] and e["speed_ratio"] <= 0.5),
    ("crossing>0.5x", lambda e: not e["head_on"] and e["speed_ratio"] > 0.5),
    ("head-on", lambda e: e["head_on"]),
)


def _row(family: str, controller: str, plant: str, eps: list[dict]) -> dict:
    won = [e for e in eps if success(e)]
    classes = [classify(e) for e in eps]
    lo, hi = wilson(len(won), len(eps))
    ratios = [e["path_length_m"] / s for e in won if (s := _straight(e))]
    clear = [e["min_clearance_m"] for e in eps if e.get("min_clearance_m") is not None]
    return {
        "family": family, "controller": controller, "plant": plant, "n": len(eps),
        "seeds": sorted(int(e["seed"]) for e in eps), "success": len(won), "success_rate": len(won) / len(eps),
        "ci_low": lo, "ci_high": hi, "failures": {f: classes.count(f) for f in FAILURES},
        "failed": [[int(e["seed"]), c] for e, c in zip(eps, classes) if c is not None],
        "median_time_to_goal_s": _median([e["time_to_goal_s"] for e in won]),
        "median_path_ratio": _median(ratios),
        "min_clearance_m": float(min(clear)) if clear else None,
    }


def format_table(rows: list[dict]) -> str:
    """The rows of :func:`aggregate` as a text table."""
    w = max([14] + [len(r["family"]) + 1 for r in rows])
    head = (f"{'family':{w}}{'ctrl':5}{'plant':10}{'n':>5}{'success':>9}{'95% CI':>14}  "
            + "".join(f"{f:>9}" for f in FAILURES) + f"{'t goal':>8}{'path/L':>8}{'min clr':>9}")
    lines = [head]
    for r in rows:
        t = "-" if r["median_time_to_goal_s"] is None else f"{r['median_time_to_goal_s']:.1f}s"
        pr = "-" if r["median_path_ratio"] is None else f"{r['median_path_ratio']:.2f}"
        mc = "-" if r["min_clearance_m"] is None else f"{1000 * r['min_clearance_m']:.1f}mm"
        ci = f"{100 * r['ci_low']:.1f}-{100 * r['ci_high']:.1f}%"
        lines.append(f"{r['family']:{w}}{r['controller']:5}{r['plant']:10}{r['n']:>5}"
                     f"{100 * r['success_rate']:>8.1f}%{ci:>14}  " + "".join(f"{r['failures'][f]:>9}" for f in FAILURES)
                     + f"{t:>8}{pr:>8}{mc:>9}")
    return "\n".join(lines)


def write_json(rows: list[dict], path, **about) -> pathlib.Path:
    """The rows as JSON (the same keys as the table), with ``about`` (how they were made) beside them."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({**about, "rows": rows}, indent=2) + "\n")
    return path


def plot(rows: list[dict], stem) -> list[pathlib.Path]:
    """Success rate with its Wilson interval per family, one marker per controller; ``stem``.png and .svg.

    Object-oriented matplotlib on the Agg canvas: the global backend is left as it is.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [r for r in rows if "subset_of" not in r]
    families = list(dict.fromkeys(r["family"] for r in rows))
    series = list(dict.fromkeys((r["controller"], r["plant"]) for r in rows))
    fig = Figure(figsize=(max(4.0, 1.2 * len(families) + 2), 3.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    width = 0.7 / max(len(series), 1)
    for j, (controller, plant) in enumerate(series):
        sel = [(families.index(r["family"]), r) for r in rows if (r["controller"], r["plant"]) == (controller, plant)]
        x = np.array([i for i, _ in sel]) + (j - (len(series) - 1) / 2) * width
        y = np.array([r["success_rate"] for _, r in sel])
        err = np.clip([[r["success_rate"] - r["ci_low"] for _, r in sel],
                       [r["ci_high"] - r["success_rate"] for _, r in sel]], 0.0, None)
        ax.errorbar(x, 100 * y, yerr=100 * err, fmt="o", capsize=3, label=f"{controller.upper()} ({plant})")
    ax.set_xticks(range(len(families)), families)
    ax.set_ylim(-2, 102)
    ax.set_ylabel("success, % (Wilson 95 %)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    stem = pathlib.Path(stem)
    out = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    for p in out:
        fig.savefig(p, dpi=120)
    return out


# --- running the scenes ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SceneJob:
    """One drawn scene, run with each controller on the same draw (paired seeds): ``family`` (a name of
    :data:`mjsoft.scenes.FAMILIES` or a :class:`mjsoft.scenes.Folder`), the seed, the base, the plant
    (None: the draw's), the controllers, ``label`` (the family's name in the results), the records'
    folder ``out`` (None: no record) and level ``log``, and ``duration`` (s; None: the draw's 60 s)."""

    family: Any
    seed: int
    base: str = "fixed"
    plant: str | None = None
    controllers: tuple = ("mfi", "apf")
    label: str = ""
    out: str | None = None
    log: str = "summary"
    duration: float | None = None

    def __str__(self) -> str:
        return f"{self.label} seed {self.seed}"


def _scene(data: dict, plant, duration):
    from mjsoft import suite, tasks

    task = tasks.task_from_dict(data).with_plant(plant)
    task = task if duration is None else dataclasses.replace(task, duration=float(duration))
    return task, suite.make_environment(task, random=0)


def run_scene(job: SceneJob) -> list[dict]:
    """Draw the job's scene and run it with each controller on one environment (this process's
    :func:`mjsoft.sweep.worker_cache`: a folder family's file is built once per worker). One result per
    controller: the episode's metrics, ``family``, the tip's last :data:`WINDOW` s (:class:`TipTrail`)
    and ``record``. A draw that cannot be made or loaded gives ``[{family, seed, error}]`` instead."""
    from mjsoft import episode, scenes, sweep

    try:
        data = scenes.draw(job.family, job.seed, base=job.base)
        task, env = sweep.worker_cache(("scene", sweep.cache_key(data), job.plant, job.duration),
                                       lambda: _scene(data, job.plant, job.duration))
    except MjsoftError as err:
        return [{"family": job.label, "seed": job.seed, "error": str(err)}]
    out = []
    moving = scenes.motion_summary(data) if any("motion" in o for o in data.get("obstacle", [])) else {}
    for c in job.controllers:
        trail = TipTrail(task.control_dt)
        m, path = episode.run_episode(task, c, seed=job.seed, env=env, out_dir=job.out,
                                      log=job.log if job.out else "none", observers=(trail,),
                                      name=episode.record_name(task.name, c, task.plant, job.seed))
        out.append({**m, "family": job.label, **trail.fields(env.task.sampled.goal), **moving,
                    "record": None if path is None else str(path)})
    return out
