"""``mjsoft bench kinematics``, ``bench model``, ``bench episode``, ``bench sweep``: speed figures printed by a
command, never asserted in tests. Ratios are measured in one run, on the same machine, back to back.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from mjsoft import kinematics as K
from mjsoft import plants, suite, sweep_bench, tasks, validate
from mjsoft.arm import load_arm
from mjsoft.cli import argtypes
from mjsoft.episode import run_episode
from mjsoft.model import links_or_default


def _per_call(fn, qs, repeats: int) -> float:
    """Best-of-5 mean seconds per call of ``fn(q)``, q cycling through the rows of ``qs``."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for i in range(repeats):
            fn(qs[i % len(qs)])
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def kinematics(args) -> int:
    """Public tip transform + analytic Jacobian vs forward differences over the public transform (sim3)."""
    arm = load_arm(getattr(args, "arm", None) or "sim3")
    qs = np.random.default_rng(0).uniform(arm.q_min, arm.q_max, size=(64, arm.n_chambers))
    tip = [(arm.n_segments, 1.0)]
    body = tip + K.active_points(arm, 3)
    n = 300 if getattr(args, "quick", False) else 2000
    t_pos = _per_call(lambda q: K.points_and_jacobians(arm, q, tip), qs, n)
    t_pose = _per_call(lambda q: K.points_and_jacobians(arm, q, tip, angular=True), qs, n)
    t_fd = _per_call(lambda q: (K.point_transform(arm, q), K.point_jacobian_fd(arm, q)), qs, max(n // 4, 50))
    t_body = _per_call(lambda q: K.points_and_jacobians(arm, q, body), qs, n)
    err = max(np.abs(K.points_and_jacobians(arm, q, tip)[1][0] - K.point_jacobian_fd(arm, q)).max() for q in qs[:8])
    print(f"mjsoft bench kinematics  arm={arm.name}  (numpy, one core, best of 5)")
    print(f"  tip position + position Jacobian         {t_pos * 1e6:8.1f} us/call   (target <= 30 us)")
    print(f"  tip pose + position and angular J        {t_pose * 1e6:8.1f} us/call")
    print(f"  tip transform + forward-difference J     {t_fd * 1e6:8.1f} us/call")
    print(f"  speed-up analytic vs finite difference   {t_fd / t_pos:8.1f} x      (target >= 5 x; "
          f"{t_fd / t_pose:.1f} x with the angular part)")
    print(f"  tip + {len(body) - 1} active points, all Jacobians   {t_body * 1e6:8.1f} us/call   (controller step)")
    print(f"  forward-difference Jacobian error        {err:8.1e} (max abs, delta = 1e-6 m)")
    return 0


def _steps_per_second(physics, seconds: float, rng) -> float:
    lo, hi = physics.control_limits()
    n_ctrl = max(1, round(0.02 / physics.model.opt.timestep))   # a new command every 20 ms
    physics.reset()
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        physics.set_command(rng.uniform(lo, hi))
        physics.step(n_ctrl)
        steps += n_ctrl
        if physics.status != "ok":
            physics.reset()
    return steps / (time.perf_counter() - t0)


def model(args) -> int:
    """``mjsoft bench model``: steps/s per arm, plant and links per segment, beside the validation error.

    One core (the caller's process); a new random command every 20 ms of simulated time.
    ``args.quick`` shortens the timing and the validation.
    """
    if getattr(args, "reference", None) == "cosserat":
        return _model_against_cosserat(args)
    quick = bool(getattr(args, "quick", False))
    seconds = 0.5 if quick else 2.0
    samples = 4 if quick else 20
    rng = np.random.default_rng(0)
    print("steps/s on this process's core, a new random command every 20 ms of simulated time (the kinematic "
          "plant updates once per command); tip error: validation, gravity off, seeded random commands")
    print(f"{'arm':7s} {'plant':10s} {'links':>5s} {'nv':>4s} {'dt ms':>6s} {'steps/s':>9s} {'x real':>7s} "
          f"{'tip p95 mm':>10s} {'tip p95 %':>9s}  target")
    for name, target in (("sim3", 10.0), ("proto2", 30.0)):
        arm = load_arm(name)
        for plant in plants.PLANTS:
            default = links_or_default(None, plant)
            for n in ((default,) if quick else sorted({4, 5, 6, 10, default})):
                ph = validate.clear_physics(arm, plant, n, False, None, None)
                sps = _steps_per_second(ph, seconds, rng)
                rt = sps * ph.model.opt.timestep
                v = validate.run_validation(arm, plant=plant, gravity=False, samples=samples, seed=1,
                                            links_per_segment=n, physics=ph)
                tgt = target if plants.PLANTS[plant].dynamic else 200.0
                mark = "*" if n == default else " "
                print(f"{name:7s} {plant:10s} {n:4d}{mark} {ph.model.nv:4d} {ph.model.opt.timestep * 1e3:6.1f} "
                      f"{sps:9.0f} {rt:7.1f} {v['tip_error_mm']['p95']:10.3f} "
                      f"{v['tip_error_pct_length']['p95']:9.3f}  >= {tgt:g}x {'ok' if rt >= tgt else 'MISS'}",
                      flush=True)
    return 0


def _model_against_cosserat(args) -> int:
    """``bench model --reference cosserat``: the MuJoCo rod and the Cosserat rod (PyElastica) at equal tip accuracy,
    side by side in one run, one core each in turn (:func:`mjsoft.validate_cases.speed_at_accuracy`)."""
    from mjsoft import validate_cases

    for name in (args.arm,) if args.arm else ("sim3", "proto2"):
        validate_cases.print_speed(validate_cases.speed_at_accuracy(name))
    return 0


class Tape:
    """An episode observer that keeps the start state and every control step's ``ctrl``, to replay the same
    physics steps with bare ``mj_step`` (the same contacts and solver work, none of the Python around it)."""

    def __init__(self):
        self.start, self.spring, self.ctrl = None, None, []

    def on_reset(self, ts, physics) -> None:
        m = physics.model.ptr
        self.start = mujoco.MjData(m)
        mujoco.mj_copyData(self.start, m, physics.data.ptr)
        self.spring = m.qpos_spring.copy()

    def on_step(self, ts, physics, action) -> None:
        self.ctrl.append(physics.data.ctrl.copy())

    def replay(self, model, n_sub: int) -> float:
        """Seconds of bare ``mj_step`` over the taped steps (``model`` restored afterwards)."""
        spring = model.qpos_spring.copy()
        model.qpos_spring[:] = self.spring
        t_raw = 0.0
        for ctrl in self.ctrl:
            self.start.ctrl[:] = ctrl
            t1 = time.perf_counter()
            mujoco.mj_step(model, self.start, n_sub)
            t_raw += time.perf_counter() - t1
        model.qpos_spring[:] = spring
        return t_raw


def _episode_and_raw(task, env) -> tuple[dict, float, float]:
    """One closed-loop episode on ``env``: (metrics, its seconds, seconds of the same physics steps raw)."""
    tape = Tape()
    t0 = time.perf_counter()
    m, _ = run_episode(task, "mfi", env=env, out_dir=None, observers=[tape])
    t_episode = time.perf_counter() - t0
    physics = env.physics
    if not physics.plant.dynamic:
        # The kinematic plant's "physics step": write joints, mj_kinematics (no dynamics to replay).
        t1 = time.perf_counter()
        for _ in range(m["steps"] * env._n_sub_steps):
            physics.step()
        return m, t_episode, time.perf_counter() - t1
    return m, t_episode, tape.replay(physics.model.ptr, env._n_sub_steps)


def episode(args) -> int:
    """Closed-loop episode cost vs the raw mj_step time of the same physics steps: the same episode
    (seed 0) run and replayed ``repeats`` times back to back, the best of each kept (a shared machine's
    load only ever adds time)."""
    quick = getattr(args, "quick", False)
    links = getattr(args, "links", None)      # the dynamic plants' links per segment (None: the default)
    repeats = 1 if quick else 3
    rows = []
    for task_name, plant in (("plane", "length"), ("plane", "kinematic"), ("prototype", "pressure")):
        task = tasks.load_task(task_name).with_plant(plant)
        env = suite.make_environment(task, random=0, time_limit=2.0 if quick else 6.0,
                                     links_per_segment=links if plants.get(plant).dynamic else None)
        runs = [_episode_and_raw(task, env) for _ in range(repeats)]
        m = runs[0][0]
        t_episode, t_raw = min(r[1] for r in runs), min(r[2] for r in runs)
        us = min(r[0]["controller_us_per_step"] for r in runs)
        rows.append((task.arm.name, task_name, plant, m["steps"], m["steps"] * env._n_sub_steps, t_episode, t_raw,
                     us, m["steps"] * task.control_dt))
    print("mjsoft bench episode  (MFI, one core; episode = env.step + policy + metrics; raw = bare mj_step "
          f"replay of the same steps; best of {repeats}; links per segment: {links or 'default'})")
    print(f"{'arm':7}{'task':10}{'plant':10}{'ctrl steps':>11}{'phys steps':>11}{'episode s':>10}{'mj_step s':>10}"
          f"{'ratio':>7}   per control step, us: {'raw':>6}{'policy':>7}{'rest':>6}{'x real time':>12}")
    for arm, name, plant, n, nphys, te, tr, us, sim_t in rows:
        raw_us = 1e6 * tr / n
        rest_us = 1e6 * te / n - raw_us - us
        print(f"{arm:7}{name:10}{plant:10}{n:>11}{nphys:>11}{te:>10.2f}{tr:>10.2f}{te / tr:>7.2f}   {'':21}"
              f"{raw_us:>6.0f}{us:>7.0f}{rest_us:>6.0f}{sim_t / te:>12.1f}")
    print("rest = environment (observation, sensing, health checks) and the episode's metrics")
    print("target: episode <= 2.0 x raw mj_step time of the same physics steps (sim3, length plant)")
    return 0


def render_frames(args) -> int:
    """Milliseconds per 480x360 frame of a plane MFI run (front view), by shadow map: the depth cue's cost."""
    import os
    import tempfile

    from mjsoft import render
    from mjsoft.record import load_record

    quick = getattr(args, "quick", False)
    task = tasks.load_task("plane")
    with tempfile.TemporaryDirectory(prefix="mjsoft-bench-") as tmp:
        env = suite.make_environment(task, random=0, time_limit=3.0 if quick else 30.0)
        _, path = run_episode(task, "mfi", env=env, out_dir=tmp)
        rec = load_record(path)
        rows = np.linspace(0, rec.n_steps - 1, 15 if quick else 80).astype(int)
        print(f"mjsoft bench render  (plane, MFI, {rec.n_steps} steps, {len(rows)} frames 480x360 front, "
              f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}; CPU = all threads of this process)")
        print(f"{'depth cue':32}{'wall ms/frame':>14}{'CPU ms/frame':>14}")
        for label, size in (("none (shadows off)", 0), (f"shadows, {render.SHADOW_SIZE} px map (default)",
                                                        render.SHADOW_SIZE), ("shadows, 4096 px map", 4096)):
            src = render.FrameSource(rec, size=(480, 360), shadow_size=size)
            src.render(rows[-1])  # warm-up: context, textures, shadow map
            t, c = time.perf_counter(), time.process_time()
            for i in rows:
                src.render(i)
            wall, cpu = (time.perf_counter() - t) / len(rows), (time.process_time() - c) / len(rows)
            src.close()
            print(f"{label:32}{1e3 * wall:>14.1f}{1e3 * cpu:>14.1f}")
    print("target: <= 30 ms a 480x360 frame with the default depth cue (software rendering, EGL llvmpipe)")
    return 0


def sweep(args) -> int:
    """``mjsoft bench sweep`` (``--quick``: 2 three-second episodes per worker; ``--links``; ``--workers``: the
    largest pool)."""
    quick = getattr(args, "quick", False)
    n = getattr(args, "workers", None)
    sweep_bench.bench_sweep(None if n in (None, "auto") else n, links_per_segment=getattr(args, "links", None),
                episodes=2 * sweep_bench.resolve_workers(n or "auto", 1 << 30) if quick else None,
                duration=3.0 if quick else 10.0)
    return 0


_TARGETS = {"kinematics": kinematics, "model": model, "episode": episode, "sweep": sweep,
            "render": render_frames}


def register(sub) -> None:
    p = sub.add_parser("bench", help="print speed figures (kinematics, model, episode, sweep, render)")
    p.add_argument("target", choices=sorted(_TARGETS))
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    p.add_argument("--arm", default=None, help="arm for the kinematics benchmark (default sim3); model --reference "
                   "cosserat: one arm (default sim3 and proto2)")
    p.add_argument("--reference", default=None, choices=("cosserat",),
                   help="model: speed at equal tip accuracy against the Cosserat rod (pip install 'mjsoft[cosserat]')")
    p.add_argument("--links", type=argtypes.links_per_segment, default=None,
                   help="episode, sweep: links per segment of the dynamic plants (default the model's)")
    p.add_argument("--workers", type=argtypes.workers, default=None, metavar="N|auto",
                   help="sweep: the largest pool timed (default auto: the cores)")
    p.set_defaults(func=lambda args: _TARGETS[args.target](args))
