"""Closed-loop episodes: ``mjsoft run``, ``mjsoft compare``, ``mjsoft demo``, ``mjsoft bench episode``.

One episode = a dm_control environment of the suite (:mod:`mjsoft.suite`) driven by a reactive
policy (MFI or the APF baseline, :mod:`mjsoft.navigation`) that sees only the TimeStep. Every run
writes a record folder (:mod:`mjsoft.record`); videos and plots are made from records.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

from mjsoft import argtypes, kinematics, record, tasks
from mjsoft.errors import MjsoftError

CONTROLLERS = ("mfi", "apf")
STATUSES = ("reached", "timeout", "collision", "diverged")
_STATUS_CODES = {"reached": record.REACHED, "timeout": record.TIMEOUT, "collision": record.COLLISION,
                 "diverged": record.DIVERGED}


def make_policy(controller: str, task: tasks.Task):
    """The named policy with the task's ``[controller]`` overrides."""
    from mjsoft.navigation import APFPolicy, MFIPolicy

    if controller not in CONTROLLERS:
        raise MjsoftError(f"controller must be one of {', '.join(CONTROLLERS)}; got {controller!r}")
    cls = MFIPolicy if controller == "mfi" else APFPolicy
    return cls(task.arm, dt=task.control_dt, sensing=task.sensing, params=task.controller_overrides(controller))


def run_episode(task: tasks.Task, controller: str = "mfi", *, seed: int = 0, plant: str | None = None,
                out_dir: str | pathlib.Path | None = "renders", name: str | None = None,
                params: dict | None = None, env=None, log_steps: bool = True,
                on_step=None) -> tuple[dict, pathlib.Path | None]:
    """Run one episode and write its record.

    Args:
        task: the task. controller: "mfi" | "apf". seed: the episode's random seed.
        plant: override the task's plant. out_dir: where the record goes (None: no record).
        params: extra entries for params.json. env: an environment to reuse (same task and plant).
        log_steps: keep the per-step log (False only without a record: the benchmark's closed loop).
        on_step: called with the physics after the reset and after every control step (or None).
    Returns:
        (metrics dict, record folder or None).
    """
    from mjsoft import suite

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= argtypes.MAX_SEED:
        raise MjsoftError(f"must be an integer in 0 .. 2**31 - 1, got {seed!r}", key="seed")
    task = task.with_plant(plant)
    if env is None:
        env = suite.make_environment(task, random=seed)
    else:
        env.task.random.seed(seed)
    policy = make_policy(controller, task)
    physics = env.physics
    arm = task.arm
    off = 2 if arm.planar else 0
    if out_dir is not None and not log_steps:
        raise ValueError("a record needs the per-step log")
    writer = record.RecordWriter(out_dir, name or record.default_name(task.name, controller)) \
        if out_dir is not None else None
    log = writer.log if writer is not None else record.StepLog()
    ctx = writer if writer is not None else _NullContext()
    with ctx:
        ts = env.reset()
        policy.reset()
        sampled = env.task.sampled
        if writer is not None:
            writer.write_task(sampled)
            writer.write_params({"controller": controller, "seed": seed, "plant": task.plant,
                                 "controller_params": _params_dict(policy.params),
                                 "control_dt": task.control_dt, "physics_timestep": physics.timestep(),
                                 "n_sub_steps": env._n_sub_steps, **(params or {})})
        log.set_static(goal=np.asarray(sampled.goal))
        q_lo, q_hi = arm.q_min.tolist(), arm.q_max.tolist()
        tip_prev = physics.tip_position().tolist()
        stats = {"path": 0.0, "collisions": 0, "clearance": math.inf, "violation": 0.0, "ctrl_s": 0.0}
        q_cmd = np.concatenate([sampled.start_base, sampled.start_q]) if off else np.asarray(sampled.start_q)

        def log_step(ts, q_cmd, rate, code):
            if not log_steps:
                return
            obs = ts.observation
            qm = obs["chamber_lengths"]
            q_meas = np.concatenate([obs["base_position"], qm]) if off else qm
            base_xy = q_cmd[:2] if off else None
            tip_cmd = kinematics.point_transform(arm, q_cmd[off:], arm.n_segments, 1.0, base_xy)[:3, 3]
            query = np.vstack([obs["tip_position"][None], obs["body_points"]])
            log.append(time=physics.data.time, q_command=q_cmd, q_measured=q_meas, tip_command=tip_cmd,
                       tip_measured=obs["tip_position"], sensed_points=obs["sensed_points"],
                       sensed_valid=obs["sensed_valid"] > 0.5, sensed_from=query, action=rate, status=code,
                       qpos=physics.data.qpos)

        log_step(ts, q_cmd, np.zeros(arm.n_action), record.RUNNING)
        if on_step is not None:
            on_step(physics)
        while not ts.last():
            t0 = time.perf_counter()
            action = policy(ts)
            stats["ctrl_s"] += time.perf_counter() - t0
            rate = (action - q_cmd) / task.control_dt
            q_cmd = np.asarray(action, dtype=float)
            ts = env.step(action)
            tip = ts.observation["tip_position"].tolist()
            stats["path"] += math.dist(tip, tip_prev)
            tip_prev = tip
            # Contact = a link's signed distance to an obstacle below zero (geom margins are 0, so this
            # is where mj_collision reports a contact; one distance pass serves both metrics).
            clearance = physics.min_clearance() if sampled.obstacles else math.inf
            contacts = clearance < 0.0
            stats["collisions"] += int(contacts)
            stats["clearance"] = min(stats["clearance"], clearance)
            qm = ts.observation["chamber_lengths"].tolist()
            stats["violation"] = max(stats["violation"], max(max(a - x, x - b) for x, a, b in zip(qm, q_lo, q_hi)))
            code = record.RUNNING
            if physics.status != "ok":
                code = record.DIVERGED
            elif env.task.reached_time is not None:
                code = record.REACHED
            elif contacts:
                code = record.COLLISION
            log_step(ts, q_cmd, rate, code)
            if on_step is not None:
                on_step(physics)
        n_steps = int(round(physics.data.time / task.control_dt))
        final_error = env.task.goal_distance(physics)
        reached_time = env.task.reached_time
        if physics.status != "ok":
            status = "diverged"
        elif stats["collisions"]:
            status = "collision"
        elif reached_time is not None:
            status = "reached"
        else:
            status = "timeout"
        if log_steps and len(log) > 1:
            # The last row carries how the episode ended (a time-limit end shows as "timeout").
            log.amend_last(status=_STATUS_CODES[status])
        metrics = {
            "task": task.name, "controller": controller, "plant": task.plant, "seed": seed, "status": status,
            "reached": reached_time is not None, "time_to_goal_s": reached_time,
            "final_error_m": final_error,
            "min_clearance_m": None if math.isinf(stats["clearance"]) else stats["clearance"],
            "collisions": stats["collisions"], "path_length_m": stats["path"],
            "max_actuator_violation_m": stats["violation"], "steps": n_steps,
            "sim_time_s": float(physics.data.time), "controller_us_per_step": 1e6 * stats["ctrl_s"] / max(n_steps, 1),
        }
        if writer is not None:
            writer.write_metrics(metrics)
    return metrics, (writer.path if writer is not None else None)


class _NullContext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _params_dict(params) -> dict:
    import dataclasses

    return {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}


def summary_line(m: dict) -> str:
    t = "-" if m["time_to_goal_s"] is None else f"{m['time_to_goal_s']:.2f} s"
    c = "-" if m["min_clearance_m"] is None else f"{1000 * m['min_clearance_m']:.1f} mm"
    return (f"{m['task']} {m['controller'].upper()} plant={m['plant']} seed={m['seed']}: {m['status']}  "
            f"time to goal {t}  final error {1000 * m['final_error_m']:.1f} mm  min clearance {c}  "
            f"collisions {m['collisions']}  path {m['path_length_m']:.3f} m")


# --- compare ----------------------------------------------------------------------------------------
def compare(task: tasks.Task, seeds: int = 20, *, plant: str | None = None, out_dir="renders",
            progress: bool = True, keep_records: bool = True) -> tuple[dict, pathlib.Path]:
    """MFI and APF on the same seeds. Returns (summary dict, compare folder)."""
    from tqdm import tqdm

    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise MjsoftError(f"must be a positive integer, got {seeds!r}", key="seeds")

    from mjsoft import suite

    task = task.with_plant(plant)
    folder = pathlib.Path(out_dir) / record.default_name(f"compare-{task.name}", task.plant)
    folder.mkdir(parents=True, exist_ok=True)
    runs: dict[str, list] = {c: [] for c in CONTROLLERS}
    env = suite.make_environment(task, random=0)
    bar = tqdm(total=2 * seeds, desc=f"compare {task.name} ({task.plant})", unit="run", disable=not progress,
               file=sys.stderr)
    paths: dict[str, pathlib.Path | None] = {}
    for seed in range(seeds):
        for c in CONTROLLERS:
            keep = keep_records or seed == 0
            m, path = run_episode(task, c, seed=seed, env=env, out_dir=folder if keep else None,
                                  name=f"{c}-seed{seed}")
            runs[c].append(m)
            if seed == 0:
                paths[c] = path
            bar.set_postfix_str(f"{c} seed {seed}: {m['status']}")
            bar.update()
    bar.close()
    table = {c: _aggregate(runs[c]) for c in CONTROLLERS}
    summary = {"task": task.name, "plant": task.plant, "seeds": seeds, "table": table, "runs": runs,
               "records": {c: str(p) for c, p in paths.items()}}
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
    rows = [f"{summary['task']} ({summary['plant']} plant), {summary['seeds']} seeds",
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


# --- CLI --------------------------------------------------------------------------------------------
def _media(args, rec_path_a, rec_path_b=None, stem=None):
    """Write the requested video (single or side by side)."""
    if not getattr(args, "video", None):
        return None
    from mjsoft import render

    size = render.parse_size(args.size)
    if rec_path_b is None:
        return render.render_record(rec_path_a, args.video, camera=args.camera, size=size, fps=args.fps)
    return render.render_side_by_side(rec_path_a, rec_path_b, args.video, labels=("MFI", "APF"),
                                      camera=args.camera, size=size, fps=args.fps)


def _check_outputs(args) -> None:
    """Every output argument checked before anything is simulated (a bad one costs no run)."""
    if getattr(args, "video", None):
        from mjsoft import render

        render.check_video_request(args.video, args.size, args.fps, args.camera)
    if args.json:
        record.check_output_file(args.json, "--json")
    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        raise MjsoftError(f"{args.out!r} is a file, not a folder", key="--out")
    record.check_output_file(out / "x", "--out")


def _run_cmd(args) -> int:
    task = tasks.load_task(args.task)
    _check_outputs(args)
    m, path = run_episode(task, args.controller, seed=args.seed, plant=args.plant, out_dir=args.out,
                          params={"command": " ".join(sys.argv)})
    print(summary_line(m))
    print(f"record: {path}")
    with _OutputsAfter(path):
        if args.json:
            record.write_json(args.json, m)
        video = _media(args, path)
    if video:
        print(f"video: {video}")
    return 0


class _OutputsAfter:
    """Outputs written after a run: a file-system failure there is one line, and the record stays."""

    def __init__(self, kept):
        self.kept = kept

    def __enter__(self):
        return self

    def __exit__(self, kind, err, tb):
        if kind is not None and issubclass(kind, OSError):
            raise MjsoftError(f"cannot write {err.filename or 'an output'} ({err.strerror}); the run's record "
                              f"is kept in {self.kept}") from None
        return False


def _compare_cmd(args) -> int:
    from mjsoft import plots

    task = tasks.load_task(args.task)
    _check_outputs(args)
    summary, folder = compare(task, args.seeds, plant=args.plant, out_dir=args.out,
                              keep_records=not args.first_only)
    print(format_table(summary))
    recs = summary["records"]
    figs = plots.plot_comparison({"MFI": recs["mfi"], "APF": recs["apf"]}, folder / "comparison",
                                 title=f"{task.name} ({summary['plant']} plant), seed 0")
    print(f"plots: {', '.join(str(f) for f in figs)}")
    with _OutputsAfter(folder):
        if args.json:
            record.write_json(args.json, {k: v for k, v in summary.items() if k != "runs"} | {"runs": summary["runs"]})
        video = _media(args, recs["mfi"], recs["apf"])
    if video:
        print(f"video: {video}")
    print(f"records: {folder}")
    return 0


def _demo_cmd(args) -> int:
    """The README's main job: scene (a), MFI against APF, table + Fig. 4-style plot + side-by-side video."""
    out = pathlib.Path(args.out)
    ns = argparse.Namespace(task="plane", seeds=args.seeds, plant=None, out=str(out), json=str(out / "demo.json"),
                            first_only=True, video=str(out / "demo_plane_mfi_vs_apf.mp4"), camera="front",
                            size="480x360", fps=15)
    return _compare_cmd(ns)


def bench_episode(args) -> int:
    """Closed-loop episode cost vs the raw mj_step time of the same physics steps (one run).

    The same physics steps: the episode's start state and its per-control-step ``ctrl`` are recorded,
    then replayed with bare ``mj_step`` calls on a copy of that start state (the same contacts and
    solver work as in the closed loop, none of the Python around it).
    """
    import mujoco

    from mjsoft import suite

    quick = getattr(args, "quick", False)
    links = getattr(args, "links", None)      # the dynamic plants' links per segment (None: the default)
    rows = []
    for task_name, plant in (("plane", "length"), ("plane", "kinematic"), ("prototype", "pressure")):
        task = tasks.load_task(task_name).with_plant(plant)
        env = suite.make_environment(task, random=0, time_limit=2.0 if quick else 6.0,
                                     links_per_segment=None if plant == "kinematic" else links)
        tape: dict = {"ctrl": []}

        def on_step(physics, tape=tape):
            if "start" not in tape:
                m = physics.model.ptr
                tape["start"] = mujoco.MjData(m)
                mujoco.mj_copyData(tape["start"], m, physics.data.ptr)
                tape["spring"] = m.qpos_spring.copy()
            else:
                tape["ctrl"].append(physics.data.ctrl.copy())

        t0 = time.perf_counter()
        m, _ = run_episode(task, "mfi", env=env, out_dir=None, log_steps=False, on_step=on_step)
        t_episode = time.perf_counter() - t0
        n_sub = env._n_sub_steps
        n_phys = m["steps"] * n_sub
        physics = env.physics
        mm = physics.model.ptr
        if plant == "kinematic":
            # The kinematic plant's "physics step": write joints, mj_kinematics (no dynamics to replay).
            t1 = time.perf_counter()
            for _ in range(n_phys):
                physics.step()
            t_raw = time.perf_counter() - t1
        else:
            dd = tape["start"]
            spring = mm.qpos_spring.copy()
            mm.qpos_spring[:] = tape["spring"]
            t_raw = 0.0
            for ctrl in tape["ctrl"]:
                dd.ctrl[:] = ctrl
                t1 = time.perf_counter()
                mujoco.mj_step(mm, dd, n_sub)
                t_raw += time.perf_counter() - t1
            mm.qpos_spring[:] = spring
        rows.append((task_name, plant, m["steps"], n_phys, t_episode, t_raw, m["controller_us_per_step"]))
    print("mjsoft bench episode  (MFI, one core; episode = env.step + policy + metrics; raw = bare mj_step "
          f"replay of the same steps; links per segment: {links or 'default'})")
    print(f"{'task':10}{'plant':10}{'ctrl steps':>11}{'phys steps':>11}{'episode s':>10}{'mj_step s':>10}"
          f"{'ratio':>7}   per control step, us: {'raw':>6}{'policy':>7}{'rest':>6}{'x real time':>12}")
    for name, plant, n, nphys, te, tr, us in rows:
        sim_t = n * tasks.load_task(name).control_dt
        raw_us = 1e6 * tr / n
        rest_us = 1e6 * te / n - raw_us - us
        print(f"{name:10}{plant:10}{n:>11}{nphys:>11}{te:>10.2f}{tr:>10.2f}{te / tr:>7.2f}   {'':21}{raw_us:>6.0f}"
              f"{us:>7.0f}{rest_us:>6.0f}{sim_t / te:>12.1f}")
    print("rest = environment (observation, sensing, health checks) and the episode's metrics")
    print("target: episode <= 1.5 x raw mj_step time of the same physics steps (dynamic plants)")
    return 0


def _common(p, video=True):
    p.add_argument("task", help=f"shipped task ({', '.join(tasks.available_tasks())}) or a task TOML file")
    p.add_argument("--plant", choices=tasks.PLANTS, default=None, help="override the task's plant")
    p.add_argument("--out", default="renders", help="folder for the run record(s) (default renders/)")
    p.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    if video:
        p.add_argument("--video", default=None, help="write a video (.mp4 or .gif) of the run")
        p.add_argument("--camera", default="front", help="camera name (front, side, top)")
        p.add_argument("--size", default="480x360", help="frame size WxH (default 480x360)")
        p.add_argument("--fps", type=float, default=15.0, help="video frame rate (default 15)")


def add_cli(sub) -> None:
    p = sub.add_parser("run", help="one closed-loop episode of a task")
    _common(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="mfi")
    p.add_argument("--seed", type=argtypes.seed, default=0, help="episode seed, 0 to 2**31 - 1 (default 0)")
    p.set_defaults(func=_run_cmd)
    p = sub.add_parser("compare", help="MFI and APF on the same seeds: table, plots, video")
    _common(p)
    p.add_argument("--seeds", type=argtypes.positive_int, default=20)
    p.add_argument("--first-only", action="store_true", help="keep only the seed-0 records")
    p.set_defaults(func=_compare_cmd)
    p = sub.add_parser("demo", help="scene (a): MFI vs APF table, Fig. 4-style plot and side-by-side video")
    p.add_argument("--seeds", type=argtypes.positive_int, default=5)
    p.add_argument("--out", default="renders/demo")
    p.set_defaults(func=_demo_cmd)
