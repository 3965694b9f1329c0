"""Closed-loop episodes: a dm_control environment of the suite (:mod:`mjsoft.suite`) driven by a reactive
policy (MFI or the APF baseline, :mod:`mjsoft.navigation`) that sees only the TimeStep.

:func:`run_episode` is a short loop; what is measured or kept is done by observers, each called with
``on_reset(ts, physics)`` after the reset and ``on_step(ts, physics, action)`` after every control step:
:class:`EpisodeMetrics` (path, clearance, contacts, actuator violation, status) and :class:`StepRecorder`
(the per-step log of a record, :mod:`mjsoft.record`); callers add their own (the benchmark's tape).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import operator
import pathlib
import time

import numpy as np

from mjsoft import kinematics, record, steplog, tasks
from mjsoft.errors import MjsoftError

CONTROLLERS = ("mfi", "apf")
STATUSES = ("reached", "timeout", "collision", "diverged")
LOG_LEVELS = ("full", "summary", "none")   # per-step log + summary, summary only (no log.npz), no record
MAX_SEED = 2**31 - 1                       # dm_control seeds the task's RandomState with it
_STATUS_CODES = {"reached": steplog.REACHED, "timeout": steplog.TIMEOUT, "collision": steplog.COLLISION,
                 "diverged": steplog.DIVERGED}


def make_policy(controller: str, task: tasks.TaskSpec):
    """The named policy with the task's ``[controller]`` overrides."""
    from mjsoft.navigation import APFPolicy, MFIPolicy

    if controller not in CONTROLLERS:
        raise MjsoftError(f"controller must be one of {', '.join(CONTROLLERS)}; got {controller!r}")
    cls = MFIPolicy if controller == "mfi" else APFPolicy
    return cls(task.arm, dt=task.control_dt, sensing=task.sensing, params=task.controller_overrides(controller))


def record_name(task_name: str, controller: str, plant: str, seed: int, *, stamp: bool = True) -> str:
    """A record folder name: ``<task>-<controller>-<plant>-s<seed>[-<UTC time>]``, e.g. ``plane-mfi-length-s0007``."""
    return record.default_name(task_name, controller, plant, f"s{seed:04d}", stamp=stamp)


class EpisodeMetrics:
    """Path length, closest clearance, contact steps, actuator violation and the per-step status code.

    Contact = a link's signed distance to an obstacle below zero (geom margins are 0, so this is where
    mj_collision reports a contact; one distance pass serves both metrics).
    """

    def __init__(self, arm, env_task):
        self._q_lo, self._q_hi = arm.q_min.tolist(), arm.q_max.tolist()
        self._env_task = env_task

    def on_reset(self, ts, physics) -> None:
        self.path, self.collisions, self.clearance, self.violation = 0.0, 0, math.inf, 0.0
        self.code = steplog.RUNNING
        self._tip = physics.tip_position().tolist()
        self._obstacles = bool(self._env_task.sampled.obstacles)

    def on_step(self, ts, physics, action) -> None:
        tip = ts.observation["tip_position"].tolist()
        self.path += math.dist(tip, self._tip)
        self._tip = tip
        # Only a clearance below the smallest so far, or below 0 (a contact), changes a metric.
        clearance = physics.min_clearance(max(self.clearance, 0.0)) if self._obstacles else math.inf
        contacts = clearance < 0.0
        self.collisions += int(contacts)
        self.clearance = min(self.clearance, clearance)
        qm = ts.observation["chamber_lengths"].tolist()
        self.violation = max(self.violation, max(map(operator.sub, self._q_lo, qm)),
                             max(map(operator.sub, qm, self._q_hi)))
        if physics.status != "ok":
            self.code = steplog.DIVERGED
        elif self._env_task.reached_time is not None:
            self.code = steplog.REACHED
        elif contacts:
            self.code = steplog.COLLISION
        else:
            self.code = steplog.RUNNING

    def summary(self, task, controller: str, seed: int, physics, ctrl_s: float) -> dict:
        """The episode's metrics (``ctrl_s``: seconds spent in the policy)."""
        env_task, n_steps = self._env_task, int(round(physics.data.time / task.control_dt))
        reached = env_task.reached_time
        status = "diverged" if physics.status != "ok" else "collision" if self.collisions else \
            "reached" if reached is not None else "timeout"
        return {
            "task": task.name, "controller": controller, "plant": task.plant, "seed": seed, "status": status,
            "reached": reached is not None, "time_to_goal_s": reached, "final_error_m": env_task.goal_distance(physics),
            "min_clearance_m": None if math.isinf(self.clearance) else self.clearance,
            "collisions": self.collisions, "path_length_m": self.path, "max_actuator_violation_m": self.violation,
            "steps": n_steps, "sim_time_s": float(physics.data.time),
            "controller_us_per_step": 1e6 * ctrl_s / max(n_steps, 1),
        }


class StepRecorder:
    """Fills a :class:`mjsoft.steplog.StepLog` with one row per control step (``metrics`` gives the status)."""

    def __init__(self, log: steplog.StepLog, arm, env_task, control_dt: float, metrics: EpisodeMetrics):
        self.log, self._arm, self._env_task, self._dt, self._metrics = log, arm, env_task, control_dt, metrics
        self._off = 2 if arm.planar else 0

    def on_reset(self, ts, physics) -> None:
        s = self._env_task.sampled
        self.log.set_static(goal=np.asarray(s.goal))
        self._q = np.concatenate([s.start_base, s.start_q]) if self._off else np.asarray(s.start_q)
        self._append(ts, physics, np.zeros(self._arm.n_action), steplog.RUNNING)

    def on_step(self, ts, physics, action) -> None:
        rate = (action - self._q) / self._dt
        self._q = np.asarray(action, dtype=float)
        self._append(ts, physics, rate, self._metrics.code)

    def _append(self, ts, physics, rate, code) -> None:
        arm, off, q, obs = self._arm, self._off, self._q, ts.observation
        qm = obs["chamber_lengths"]
        tip_cmd = kinematics.point_transform(arm, q[off:], arm.n_segments, 1.0, q[:2] if off else None)[:3, 3]
        self.log.append(time=physics.data.time, q_command=q,
                        q_measured=np.concatenate([obs["base_position"], qm]) if off else qm,
                        tip_command=tip_cmd, tip_measured=obs["tip_position"], sensed_points=obs["sensed_points"],
                        sensed_valid=obs["sensed_valid"] > 0.5,
                        sensed_from=np.vstack([obs["tip_position"][None], obs["body_points"]]),
                        action=rate, status=code, qpos=physics.data.qpos,
                        **({"mocap_pos": physics.data.mocap_pos} if physics.model.nmocap else {}))


def run_episode(task: tasks.TaskSpec, controller: str = "mfi", *, seed: int = 0, plant: str | None = None,
                out_dir: str | pathlib.Path | None = "renders", name: str | None = None,
                params: dict | None = None, env=None, log: str = "full",
                observers=()) -> tuple[dict, pathlib.Path | None]:
    """Run one episode and write its record.

    Args:
        task: the task. controller: "mfi" | "apf". seed: the episode's random seed.
        plant: override the task's plant. out_dir: where the record goes (None: no record).
        params: extra entries for params.json. env: an environment to reuse (same task and plant).
        log: "full" (record with the per-step log and the model), "summary" (record without them) or
            "none" (no record).
        observers: more objects with ``on_reset(ts, physics)`` and ``on_step(ts, physics, action)``.
    Returns:
        (metrics dict, record folder or None).
    """
    from mjsoft import suite

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise MjsoftError(f"must be an integer in 0 .. 2**31 - 1, got {seed!r}", key="seed")
    if log not in LOG_LEVELS:
        raise MjsoftError(f"must be one of {', '.join(LOG_LEVELS)}, got {log!r}", key="log")
    task = task.with_plant(plant)
    if env is None:
        env = suite.make_environment(task, random=seed)
    else:
        env.task.random.seed(seed)
    policy, physics, metrics = make_policy(controller, task), env.physics, EpisodeMetrics(task.arm, env.task)
    writer = None if out_dir is None or log == "none" else record.RecordWriter(
        out_dir, name or record_name(task.name, controller, task.plant, seed), steps=log == "full")
    watch = [metrics, *([StepRecorder(writer.log, task.arm, env.task, task.control_dt, metrics)]
                        if writer is not None and log == "full" else []), *observers]
    with writer or contextlib.nullcontext():
        ts = env.reset()
        policy.reset()
        if writer is not None:
            writer.write_task(env.task.sampled)
            writer.write_params({"controller": controller, "seed": seed, "plant": task.plant,
                                 "controller_params": dataclasses.asdict(policy.params),
                                 "control_dt": task.control_dt, "physics_timestep": physics.timestep(),
                                 "n_sub_steps": env._n_sub_steps, "links_per_segment": physics.links_per_segment,
                                 **(params or {})})
        for o in watch:
            o.on_reset(ts, physics)
        ctrl_s = 0.0
        while not ts.last():
            t0 = time.perf_counter()
            action = policy(ts)
            ctrl_s += time.perf_counter() - t0
            ts = env.step(action)
            for o in watch:
                o.on_step(ts, physics, action)
        m = metrics.summary(task, controller, seed, physics, ctrl_s)
        if writer is not None and log == "full":
            if len(writer.log) > 1:  # the last row carries how the episode ended (time limit: "timeout")
                writer.log.amend_last(status=_STATUS_CODES[m["status"]])
            writer.write_model(model_xml(env.task.sampled, physics))
        if writer is not None:
            writer.write_metrics(m)
    return m, (writer.path if writer is not None else None)


def model_xml(sampled: tasks.TaskSpec, physics) -> str:
    """MJCF of the model an episode ran on: the episode's goal and obstacles, the physics' links and step."""
    from mjsoft.model import build_spec

    spec = build_spec(sampled.arm, sampled.scene, links_per_segment=physics.links_per_segment,
                      plant=sampled.plant, timestep=physics.timestep())
    spec.compile()
    return spec.to_xml()


def summary_line(m: dict) -> str:
    t = "-" if m["time_to_goal_s"] is None else f"{m['time_to_goal_s']:.2f} s"
    c = "-" if m["min_clearance_m"] is None else f"{1000 * m['min_clearance_m']:.1f} mm"
    return (f"{m['task']} {m['controller'].upper()} plant={m['plant']} seed={m['seed']}: {m['status']}  "
            f"time to goal {t}  final error {1000 * m['final_error_m']:.1f} mm  min clearance {c}  "
            f"collisions {m['collisions']}  path {m['path_length_m']:.3f} m")


# --- compare ----------------------------------------------------------------------------------------
def compare(task: tasks.TaskSpec, seeds: int = 20, *, first_seed: int = 0, plant: str | None = None,
            out_dir="renders", progress: bool = True, log: str | None = None, workers=1,
            executor: str = "process", address: str | None = None) -> tuple[dict, pathlib.Path]:
    """MFI and APF on the seeds ``first_seed .. first_seed + seeds - 1``, as a sweep (:mod:`mjsoft.sweep`).

    ``log`` is each record's level (:data:`LOG_LEVELS`); None: "full" for the first seed (what the plots
    and videos are made from) and "summary" for the others. ``workers``, ``executor``, ``address``: as in
    :func:`mjsoft.sweep.run_sweep` (the metrics do not depend on them). Returns (summary dict, compare
    folder; None with ``log="none"``: nothing is written). Ctrl-C or SIGTERM stops the sweep: the summary
    then covers the finished episodes and has ``interrupted`` (the signal's name).
    """
    from mjsoft import sweep

    for key, v, lo in (("seeds", seeds, 1), ("first-seed", first_seed, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise MjsoftError(f"must be an integer >= {lo}, got {v!r}", key=key)
    if first_seed + seeds - 1 > MAX_SEED:
        raise MjsoftError(f"the last seed {first_seed + seeds - 1} is above 2**31 - 1", key="seeds")
    task = task.with_plant(plant)
    folder = None if log == "none" else pathlib.Path(out_dir) / record.default_name("compare", task.name, task.plant)
    jobs = [sweep.Job(task, c, task.plant, seed, {
        "out": None if folder is None else str(folder), "log": log or ("full" if seed == first_seed else "summary"),
        "name": record_name(task.name, c, task.plant, seed, stamp=False)})
        for seed in range(first_seed, first_seed + seeds) for c in CONTROLLERS]
    interrupted = None
    try:
        results = sweep.run_sweep(jobs, workers=workers, executor=executor, address=address, progress=progress,
                                  desc=f"compare {task.name} ({task.plant})")
    except sweep.SweepInterrupted as stop:
        results, interrupted = stop.results, stop.signal
        jobs = [jobs[i] for i, _ in stop.done]
    runs: dict[str, list] = {c: [] for c in CONTROLLERS}
    paths: dict[str, str] = {}
    for job, m in zip(jobs, results):
        if job.seed == first_seed and job.options["log"] == "full" and m["record"] is not None:
            paths[job.controller] = m["record"]
        runs[job.controller].append({k: v for k, v in m.items() if k != "record"})
    table = {c: _aggregate(runs[c]) for c in CONTROLLERS if runs[c]}
    summary = {"task": task.name, "plant": task.plant, "seeds": seeds, "first_seed": first_seed, "table": table,
               "runs": runs, "records": paths}
    if interrupted:
        summary["interrupted"] = interrupted
    if folder is not None:
        record.write_json(folder / "compare.json", summary)
    return summary, folder


def _aggregate(ms: list[dict]) -> dict:
    reached = [m for m in ms if m["reached"]]
    clear = [m["min_clearance_m"] for m in ms if m["min_clearance_m"] is not None]
    return {
        "runs": len(ms),
        "success_rate": sum(m["status"] == "reached" for m in ms) / len(ms),
        "reached_rate": len(reached) / len(ms),
        "median_time_to_goal_s": float(np.median([m["time_to_goal_s"] for m in reached])) if reached else None,
        "median_path_length_m": float(np.median([m["path_length_m"] for m in ms])),
        "min_clearance_m": float(min(clear)) if clear else None,
        "collision_steps": int(sum(m["collisions"] for m in ms)),
        "runs_with_collision": int(sum(m["collisions"] > 0 for m in ms)),
        "median_final_error_m": float(np.median([m["final_error_m"] for m in ms])),
        "statuses": {s: sum(m["status"] == s for m in ms) for s in STATUSES},
    }


def format_table(summary: dict) -> str:
    last = summary.get("first_seed", 0) + summary["seeds"] - 1
    rows = [f"{summary['task']} ({summary['plant']} plant), {summary['seeds']} seeds "
            f"({summary.get('first_seed', 0)}..{last})" + (f"; interrupted ({summary['interrupted']}): "
                                                          f"{sum(map(len, summary['runs'].values()))} runs finished"
                                                          if summary.get("interrupted") else ""),
            f"{'':6}{'success':>9}{'reached':>9}{'median t':>10}{'path':>9}{'min clear':>11}"
            f"{'collisions':>12}{'final err':>11}  statuses"]
    for c, a in summary["table"].items():
        t = "-" if a["median_time_to_goal_s"] is None else f"{a['median_time_to_goal_s']:.1f} s"
        mc = "-" if a["min_clearance_m"] is None else f"{1000 * a['min_clearance_m']:.1f} mm"
        st = ", ".join(f"{k} {v}" for k, v in a["statuses"].items() if v)
        rows.append(f"{c.upper():6}{100 * a['success_rate']:8.0f}%{100 * a['reached_rate']:8.0f}%{t:>10}"
                    f"{a['median_path_length_m']:8.3f}m{mc:>11}{a['runs_with_collision']:>7} runs"
                    f"{1000 * a['median_final_error_m']:8.1f}mm  {st}")
    return "\n".join(rows)
