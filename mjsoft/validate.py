"""Validate the MuJoCo rod against the modal kinematics; benchmark the model (``mjsoft validate``,
``mjsoft bench model``).

A validation draws seeded random commands uniformly over the whole actuator box [q_min, q_max]^3N, starts
every sample from the straight rod at rest, applies the command as a step and runs the plant to steady
state, then compares the rod with the modal kinematics of the same command: at the tip, at the end of
every segment and at the paper's body points (:func:`mjsoft.kinematics.active_points`, 3 per segment).

Steady state: checked every 10 ms of simulated time; the rod is steady when, for two checks in a row,
the tip moved less than ``TIP_RATE`` × 10 ms since the previous check and every joint speed is below
``QVEL_TOL``. The steady-state time is the first such time; a sample that is not steady after ``T_MAX``
is reported as unsettled (and still compared).
"""

from __future__ import annotations

import json
import time

import numpy as np

from mjsoft import argtypes, kinematics
from mjsoft.arm import load_arm

TIP_RATE = 1.0e-4      # m/s
QVEL_TOL = 1.0e-3      # rad/s, m/s
CHECK_EVERY = 0.01     # s
T_MAX = 8.0            # s
STEADY_RULE = (f"tip speed < {TIP_RATE * 1e3:g} mm/s and all |qvel| < {QVEL_TOL:g} over two consecutive "
               f"{CHECK_EVERY * 1e3:g} ms checks; cap {T_MAX:g} s")


def _stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def settle(physics, t_max: float = T_MAX) -> tuple[bool, float]:
    """Step ``physics`` until steady (module docstring). Returns (steady, time since the call, s)."""
    dt = physics.model.opt.timestep
    chunk = max(1, round(CHECK_EVERY / dt))
    t0 = physics.data.time
    prev = physics.tip_position()
    calm = 0
    while physics.data.time - t0 < t_max:
        physics.step(chunk)
        if physics.status != "ok":
            return False, physics.data.time - t0
        tip = physics.tip_position()
        moved = np.linalg.norm(tip - prev)
        prev = tip
        if moved < TIP_RATE * chunk * dt and np.abs(physics.data.qvel).max(initial=0.0) < QVEL_TOL:
            calm += 1
            if calm >= 2:
                return True, physics.data.time - t0
        else:
            calm = 0
    return False, physics.data.time - t0


def _max_bend(arm, q) -> float:
    from mjsoft.rod import segment_curvatures

    u, v, _ = segment_curvatures(arm, q)
    return float(np.max(np.hypot(u, v)))


def run_validation(arm, mode: str = "length", gravity: bool = False, samples: int = 50, seed: int = 0,
                   links_per_segment: int | None = None, pressure_map: str = "calibrated", *,
                   timestep: float | None = None, progress: bool = False, physics=None,
                   keep_shapes: int = 0) -> dict:
    """Compare the plant's steady shapes with the modal kinematics over seeded random commands.

    Args:
        arm: an :class:`mjsoft.arm.Arm` or a name/path for :func:`mjsoft.arm.load_arm`.
        mode: plant, "length" | "pressure" | "kinematic".
        gravity: gravity on or off.  samples: number of random commands.  seed: their seed.
        links_per_segment: PRB links per segment (default: the plant's, :func:`mjsoft.model.links_or_default`).
        pressure_map: "calibrated" | "paper" (pressure plant only).
        progress: show a tqdm bar.  physics: reuse a built :class:`SoftArmPhysics` (must match).
        keep_shapes: keep rod and kinematic backbones of the first ``keep_shapes`` samples (for plots).
    Returns:
        The JSON-ready dict (errors in mm and in % of the arm's rest length, per segment, steady times).
    """
    from mjsoft.model import links_or_default

    arm = load_arm(arm)
    n_links = links_or_default(links_per_segment, mode)
    if physics is None:
        physics = _clear_physics(arm, mode, n_links, gravity, pressure_map, timestep)
    arm = physics.arm
    rng = np.random.default_rng(seed)
    total = arm.total_length
    body = kinematics.active_points(arm, 3)
    ends = [(i, 1.0) for i in range(1, arm.n_segments + 1)]
    tip_err, body_err, seg_err, chamber_err, bends, steady_t = [], [], [], [], [], []
    unsettled, diverged = 0, 0
    reachable = []          # pressure plant: the map's pressures lie within [0, pressure_max]
    shapes = []
    wall0 = time.perf_counter()
    it = range(samples)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"validate {arm.name} {mode}", unit="sample")
    for s in it:
        q = rng.uniform(arm.q_min, arm.q_max)
        if mode == "pressure":
            p = physics.pressure_map.pressure(q)
            reachable.append(bool(np.all(p >= 0.0) and np.all(p <= arm.pressure_max)))
        physics.reset()
        physics.set_command(np.concatenate([physics.base_position(), q]) if arm.planar else q)
        if mode == "kinematic":
            physics.step()
            ok, t = True, physics.model.opt.timestep
        else:
            ok, t = settle(physics)
        if physics.status != "ok":
            diverged += 1
        elif not ok:
            unsettled += 1
        steady_t.append(t)
        tip_ref = kinematics.point_transform(arm, q)[:3, 3]
        tip_err.append(np.linalg.norm(physics.tip_position() - tip_ref))
        ref_b, _ = kinematics.points_and_jacobians(arm, q, body + ends)
        got = physics.body_points(body + ends)
        e = np.linalg.norm(got - ref_b, axis=1)
        body_err.append(e[: len(body)].max())
        seg_err.append(e[len(body):])
        chamber_err.append(np.abs(physics.chamber_lengths() - q).max())
        bends.append(_max_bend(arm, q))
        if s < keep_shapes:
            xs = [(i, x) for i in range(1, arm.n_segments + 1) for x in np.linspace(0, 1, 21)]
            shapes.append({"q": q.tolist(), "rod": physics.disc_positions().reshape(-1, 3).tolist(),
                           "kinematics": kinematics.points_and_jacobians(arm, q, xs)[0].tolist()})
    wall = time.perf_counter() - wall0
    tip_mm = np.array(tip_err) * 1e3
    body_mm = np.array(body_err) * 1e3
    seg_mm = np.array(seg_err) * 1e3
    out = {
        "arm": arm.name, "mode": mode, "gravity": bool(gravity), "samples": int(samples), "seed": int(seed),
        "links_per_segment": n_links, "timestep": float(physics.model.opt.timestep),
        "arm_length_m": total,
        "tip_error_mm": _stats(tip_mm),
        "tip_error_pct_length": _stats(tip_mm / (10.0 * total)),
        "body_error_mm": _stats(body_mm),
        "body_error_pct_length": _stats(body_mm / (10.0 * total)),
        "segment_end_error_mm": [dict(segment=i + 1, **_stats(seg_mm[:, i])) for i in range(arm.n_segments)],
        "chamber_length_error_mm": _stats(np.array(chamber_err) * 1e3),
        "steady_time_s": _stats(steady_t),
        "steady_rule": STEADY_RULE if mode != "kinematic" else "kinematic: one step",
        "unsettled": unsettled, "diverged": diverged,
        "wall_time_s": wall,
        "per_sample": {"max_bend_rad": [float(b) for b in bends], "tip_error_mm": tip_mm.tolist(),
                       "body_error_mm": body_mm.tolist()},
    }
    if mode == "pressure":
        out["pressure_map"] = pressure_map
        ok = np.array(reachable)
        out["map_clipped_samples"] = int((~ok).sum())
        if ok.any():
            out["tip_error_mm_unclipped"] = _stats(tip_mm[ok])
            out["tip_error_pct_length_unclipped"] = _stats(tip_mm[ok] / (10.0 * total))
    if gravity:
        out["sag"] = _sag(arm, mode, n_links, pressure_map, timestep)
    if shapes:
        out["shapes"] = shapes
    return out


def _clear_physics(arm, mode, n_links, gravity, pressure_map, timestep):
    """The arm alone, without floor: random commands curl the arm below its base, and a contact
    silently makes another equilibrium."""
    from mjsoft.physics import SoftArmPhysics
    from mjsoft.scene import Scene

    return SoftArmPhysics.build(arm.with_base("fixed"), Scene(floor=False), plant=mode,
                                links_per_segment=n_links, gravity=gravity, pressure_map=pressure_map,
                                timestep=timestep)


def _sag(arm, mode, n_links, pressure_map, timestep) -> dict:
    """Gravity sag of the tip: straight rod (q = 0) and a half bend, mm (vs the kinematics)."""
    if mode == "kinematic":
        return {"straight_mm": 0.0, "bent_mm": 0.0, "straight_error_mm": 0.0, "bent_error_mm": 0.0}
    ph = _clear_physics(arm, mode, n_links, True, pressure_map, timestep)
    out = {}
    for label, q in (("straight", np.zeros(arm.n_chambers)),
                     ("bent", np.tile([arm.segments[0].l_min, arm.segments[0].l_max, arm.segments[0].l_max],
                                      arm.n_segments) * 0.5)):
        q = np.clip(q, arm.q_min, arm.q_max)
        ph.reset()
        ph.set_command(q)
        settle(ph)
        d = ph.tip_position() - kinematics.point_transform(arm, q)[:3, 3]
        out[f"{label}_mm"] = float(-d[2] * 1e3)
        out[f"{label}_error_mm"] = float(np.linalg.norm(d) * 1e3)
    return out


# --- plots -------------------------------------------------------------------------------------------
def plot_validation(result: dict, path: str) -> None:
    """Tip / body error against the largest segment bending angle, and rod vs kinematic shapes (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = result.get("shapes", [])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    ps = result["per_sample"]
    ax = axes[0]
    ax.scatter(np.degrees(ps["max_bend_rad"]), ps["tip_error_mm"], s=12, label="tip")
    ax.scatter(np.degrees(ps["max_bend_rad"]), ps["body_error_mm"], s=12, marker="x", label="body points (max)")
    ax.axhline(0.01 * result["arm_length_m"] * 1e3, color="r", lw=0.8, ls="--", label="1 % of arm length")
    ax.set_xlabel("largest segment bending angle (deg)")
    ax.set_ylabel("error vs modal kinematics (mm)")
    title = f"{result['arm']} {result['mode']}" + (f" ({result['pressure_map']})" if "pressure_map" in result
                                                    else "") + f", gravity {'on' if result['gravity'] else 'off'}"
    ax.set_title(title)
    ax.legend(fontsize=8)
    for ax, (c, label) in zip(axes[1:], ((0, "x"), (1, "y"))):
        for k, sh in enumerate(shapes):
            rod, kin = np.array(sh["rod"]), np.array(sh["kinematics"])
            line, = ax.plot(kin[:, c], kin[:, 2], lw=1.5, label="kinematics" if k == 0 else None)
            ax.plot(rod[:, c], rod[:, 2], "o", ms=3, color=line.get_color(), mfc="none",
                    label="MuJoCo discs" if k == 0 else None)
        ax.set_xlabel(f"{label} (m)")
        ax.set_ylabel("z (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"shapes, {label}-z projection")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- CLI ---------------------------------------------------------------------------------------------
def _print_summary(r: dict) -> None:
    t, tp = r["tip_error_mm"], r["tip_error_pct_length"]
    b = r["body_error_mm"]
    extra = f" map={r['pressure_map']}" if "pressure_map" in r else ""
    print(f"{r['arm']} mode={r['mode']}{extra} gravity={'on' if r['gravity'] else 'off'} "
          f"samples={r['samples']} seed={r['seed']} links={r['links_per_segment']} dt={r['timestep'] * 1e3:g} ms")
    print(f"  tip error   mean {t['mean']:.3f}  p95 {t['p95']:.3f}  max {t['max']:.3f} mm   "
          f"({tp['mean']:.3f} / {tp['p95']:.3f} / {tp['max']:.3f} % of {r['arm_length_m'] * 1e3:.0f} mm)")
    print(f"  body points mean {b['mean']:.3f}  p95 {b['p95']:.3f}  max {b['max']:.3f} mm")
    for s in r["segment_end_error_mm"]:
        print(f"  segment {s['segment']} end mean {s['mean']:.3f}  p95 {s['p95']:.3f}  max {s['max']:.3f} mm")
    if "map_clipped_samples" in r:
        u = r.get("tip_error_pct_length_unclipped")
        extra = (f"; without them tip p95 {r['tip_error_mm_unclipped']['p95']:.3f} mm ({u['p95']:.3f} %)"
                 if u else "")
        print(f"  map asked for p < 0 or p > pressure_max (clipped) in {r['map_clipped_samples']} of "
              f"{r['samples']} samples{extra}")
    c = r["chamber_length_error_mm"]
    print(f"  chamber length error mean {c['mean']:.3f}  p95 {c['p95']:.3f}  max {c['max']:.3f} mm")
    st = r["steady_time_s"]
    print(f"  steady-state time mean {st['mean']:.2f}  p95 {st['p95']:.2f}  max {st['max']:.2f} s "
          f"({r['steady_rule']}); unsettled {r['unsettled']}, diverged {r['diverged']}")
    if "sag" in r:
        s = r["sag"]
        print(f"  gravity sag: straight {s['straight_mm']:.3f} mm, half bend {s['bent_mm']:.3f} mm "
              f"(tip error {s['bent_error_mm']:.3f} mm)")
    print(f"  wall time {r['wall_time_s']:.1f} s")


def _cmd_validate(args) -> int:
    arm = load_arm(args.arm)
    r = run_validation(arm, mode=args.mode, gravity=args.gravity == "on", samples=args.samples, seed=args.seed,
                       links_per_segment=args.links, pressure_map=args.pressure_map, progress=True,
                       keep_shapes=4 if args.plot else 0)
    _print_summary(r)
    if args.plot:
        plot_validation(r, args.plot)
        print(f"  plot: {args.plot}")
    if args.json:
        r.pop("shapes", None)
        with open(args.json, "w") as f:
            json.dump(r, f, indent=1)
        print(f"  json: {args.json}")
    return 0


def add_cli(subparsers) -> None:
    p = subparsers.add_parser("validate", help="compare the MuJoCo rod with the modal kinematics",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--arm", default="sim3", help="sim3 | proto2 | path to an arm TOML (default sim3)")
    p.add_argument("--mode", default="length", choices=("length", "pressure", "kinematic"))
    p.add_argument("--gravity", default="off", choices=("on", "off"))
    p.add_argument("--samples", type=argtypes.positive_int, default=50)
    p.add_argument("--seed", type=argtypes.seed, default=0)
    p.add_argument("--links", type=argtypes.links_per_segment, default=None, help="links per segment (at least 2)")
    p.add_argument("--pressure-map", default="calibrated", choices=("calibrated", "paper"))
    p.add_argument("--json", default=None, metavar="FILE")
    p.add_argument("--plot", default=None, metavar="FILE", help="PNG")
    p.set_defaults(func=_cmd_validate)


# --- benchmark ---------------------------------------------------------------------------------------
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


def bench_model(args) -> int:
    """``mjsoft bench model``: steps/s per arm, plant and links per segment, beside the validation error.

    One core (the caller's process); a new random command every 20 ms of simulated time.
    ``args.quick`` shortens the timing and the validation.
    """
    from mjsoft import plants
    from mjsoft.model import links_or_default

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
                ph = _clear_physics(arm, plant, n, False, "calibrated", None)
                sps = _steps_per_second(ph, seconds, rng)
                rt = sps * ph.model.opt.timestep
                v = run_validation(arm, mode=plant, gravity=False, samples=samples, seed=1,
                                   links_per_segment=n, physics=ph)
                tgt = target if plants.PLANTS[plant].dynamic else 200.0
                mark = "*" if n == default else " "
                print(f"{name:7s} {plant:10s} {n:4d}{mark} {ph.model.nv:4d} {ph.model.opt.timestep * 1e3:6.1f} "
                      f"{sps:9.0f} {rt:7.1f} {v['tip_error_mm']['p95']:10.3f} "
                      f"{v['tip_error_pct_length']['p95']:9.3f}  >= {tgt:g}x {'ok' if rt >= tgt else 'MISS'}",
                      flush=True)
    return 0

