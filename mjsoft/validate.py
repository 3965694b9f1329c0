"""Validate the MuJoCo rod against the modal kinematics (``mjsoft validate``, ``mjsoft bench model``).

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

import dataclasses
import time

import numpy as np

from mjsoft import kinematics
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


@dataclasses.dataclass(frozen=True)
class Sample:
    """One validation sample for a sweep worker: the physics' build arguments, the sample's index and
    its command q."""

    setup: tuple          # (arm, plant, links per segment, gravity, pressure map, timestep): clear_physics'
    index: int
    q: tuple
    keep_shape: bool = False

    def __str__(self) -> str:
        return f"sample {self.index}"


def sample_job(job: Sample) -> dict:
    """:func:`measure` one :class:`Sample` on this process's cached physics (:func:`mjsoft.sweep.worker_cache`)."""
    from mjsoft import sweep

    physics = sweep.worker_cache(("validate", sweep.cache_key(job.setup)), lambda: clear_physics(*job.setup))
    return measure(physics, job.setup[1], np.asarray(job.q), job.keep_shape)


def measure(physics, plant: str, q, keep_shape: bool = False) -> dict:
    """One sample: from the straight rod at rest, command ``q``, run to steady state, compare with the
    kinematics. Per-sample errors (m), the steady time (s), the end state and, for plots, the shapes."""
    arm = physics.arm
    body = kinematics.active_points(arm, 3)
    ends = [(i, 1.0) for i in range(1, arm.n_segments + 1)]
    reachable = None        # pressure plant: the map's pressures lie within [0, pressure_max]
    if plant == "pressure":
        p = physics.pressure_map.pressure(q)
        reachable = bool(np.all(p >= 0.0) and np.all(p <= arm.pressure_max))
    physics.reset()
    physics.set_command(np.concatenate([physics.base_position(), q]) if arm.planar else q)
    if plant == "kinematic":
        physics.step()
        ok, t = True, physics.model.opt.timestep
    else:
        ok, t = settle(physics)
    tip_ref = kinematics.point_transform(arm, q)[:3, 3]
    ref_b, _ = kinematics.points_and_jacobians(arm, q, body + ends)
    e = np.linalg.norm(physics.body_points(body + ends) - ref_b, axis=1)
    out = {"state": "diverged" if physics.status != "ok" else "ok" if ok else "unsettled", "steady_time": t,
           "tip": float(np.linalg.norm(physics.tip_position() - tip_ref)), "body": float(e[: len(body)].max()),
           "segment_ends": e[len(body):].tolist(), "chamber": float(np.abs(physics.chamber_lengths() - q).max()),
           "bend": _max_bend(arm, q), "reachable": reachable, "shape": None}
    if keep_shape:
        xs = [(i, x) for i in range(1, arm.n_segments + 1) for x in np.linspace(0, 1, 21)]
        out["shape"] = {"q": q.tolist(), "rod": physics.disc_positions().reshape(-1, 3).tolist(),
                        "kinematics": kinematics.points_and_jacobians(arm, q, xs)[0].tolist()}
    return out


def run_validation(arm, plant: str = "length", gravity: bool = False, samples: int = 50, seed: int = 0,
                   links_per_segment: int | None = None, pressure_map: str | None = None, *,
                   timestep: float | None = None, progress: bool = False, physics=None,
                   keep_shapes: int = 0, workers=1, executor: str = "process", address: str | None = None) -> dict:
    """Compare the plant's steady shapes with the modal kinematics over seeded random commands.

    Args:
        arm: an :class:`mjsoft.arm.Arm` or a name/path for :func:`mjsoft.arm.load_arm`.
        plant: "length" | "pressure" | "kinematic".
        gravity: gravity on or off.  samples: number of random commands.  seed: their seed.
        links_per_segment: PRB links per segment (default: the plant's, :func:`mjsoft.model.links_or_default`).
        pressure_map: "calibrated" | "paper" | None for the arm's own (pressure plant only).
        progress: show a tqdm bar.  physics: reuse a built :class:`SoftArmPhysics` (must match).
        keep_shapes: keep rod and kinematic backbones of the first ``keep_shapes`` samples (for plots).
        workers, executor, address: split the samples over a sweep (:func:`mjsoft.sweep.run_sweep`); the
            commands are drawn here, so every sample's numbers equal the serial run's.
    Returns:
        The JSON-ready dict (errors in mm and in % of the arm's rest length, per segment, steady times).
        Ctrl-C or SIGTERM in a sweep: the finished samples, with ``interrupted`` (the signal's name).
    """
    from mjsoft import sweep
    from mjsoft.model import links_or_default

    arm = load_arm(arm)
    n_links = links_or_default(links_per_segment, plant)
    setup = (arm, plant, n_links, gravity, pressure_map, timestep)
    if physics is None:
        physics = clear_physics(*setup)
    rng = np.random.default_rng(seed)
    jobs = [Sample(setup, s, tuple(rng.uniform(physics.arm.q_min, physics.arm.q_max)), s < keep_shapes)
            for s in range(samples)]
    arm = physics.arm
    total = arm.total_length
    local = executor == "process" and workers in (None, 1)
    wall0 = time.perf_counter()
    interrupted = None
    try:
        rows = sweep.run_sweep(jobs, (lambda j: measure(physics, plant, np.asarray(j.q), j.keep_shape)) if local
                               else sample_job, workers=1 if local else workers, executor=executor, address=address,
                               progress=progress, desc=f"validate {arm.name} {plant}")
    except sweep.SweepInterrupted as stop:
        if not stop.done:
            raise KeyboardInterrupt(stop.signal) from None
        rows, interrupted = stop.results, stop.signal
    tip_err, body_err = [r["tip"] for r in rows], [r["body"] for r in rows]
    seg_err, chamber_err = [r["segment_ends"] for r in rows], [r["chamber"] for r in rows]
    bends, steady_t = [r["bend"] for r in rows], [r["steady_time"] for r in rows]
    unsettled, diverged = (sum(r["state"] == s for r in rows) for s in ("unsettled", "diverged"))
    reachable = [r["reachable"] for r in rows if r["reachable"] is not None]
    shapes = [r["shape"] for r in rows if r["shape"] is not None]
    wall = time.perf_counter() - wall0
    tip_mm = np.array(tip_err) * 1e3
    body_mm = np.array(body_err) * 1e3
    seg_mm = np.array(seg_err) * 1e3
    out = {
        "arm": arm.name, "plant": plant, "gravity": bool(gravity), "samples": int(samples), "seed": int(seed),
        "errors_include_gravity_sag": bool(gravity),   # the kinematics carries no load
        "links_per_segment": n_links, "timestep": float(physics.model.opt.timestep),
        "arm_length_m": total,
        "tip_error_mm": _stats(tip_mm),
        "tip_error_pct_length": _stats(tip_mm / (10.0 * total)),
        "body_error_mm": _stats(body_mm),
        "body_error_pct_length": _stats(body_mm / (10.0 * total)),
        "segment_end_error_mm": [dict(segment=i + 1, **_stats(seg_mm[:, i])) for i in range(arm.n_segments)],
        "chamber_length_error_mm": _stats(np.array(chamber_err) * 1e3),
        "steady_time_s": _stats(steady_t),
        "steady_rule": STEADY_RULE if plant != "kinematic" else "kinematic: one step",
        "unsettled": unsettled, "diverged": diverged,
        "wall_time_s": wall,
        "per_sample": {"max_bend_rad": [float(b) for b in bends], "tip_error_mm": tip_mm.tolist(),
                       "body_error_mm": body_mm.tolist()},
    }
    if plant == "pressure":
        out["pressure_map"] = physics.pressure_map.name
        ok = np.array(reachable)
        out["map_clipped_samples"] = int((~ok).sum())
        if ok.any():
            out["tip_error_mm_unclipped"] = _stats(tip_mm[ok])
            out["tip_error_pct_length_unclipped"] = _stats(tip_mm[ok] / (10.0 * total))
    if interrupted:
        out["interrupted"], out["finished"] = interrupted, len(rows)
    elif gravity:
        out["sag"] = _sag(arm, plant, n_links, pressure_map, timestep)
    if shapes:
        out["shapes"] = shapes
    return out


def clear_physics(arm, plant, n_links, gravity, pressure_map, timestep):
    """The arm alone, without floor: random commands curl the arm below its base, and a contact
    silently makes another equilibrium."""
    from mjsoft.physics import SoftArmPhysics
    from mjsoft.scene import Scene

    return SoftArmPhysics.build(arm.with_base("fixed"), Scene(floor=False), plant=plant,
                                links_per_segment=n_links, gravity=gravity, pressure_map=pressure_map,
                                timestep=timestep)


def _sag(arm, plant, n_links, pressure_map, timestep) -> dict:
    """Gravity sag of the tip: straight rod (q = 0) and a half bend, mm (vs the kinematics)."""
    if plant == "kinematic":
        return {"straight_mm": 0.0, "bent_mm": 0.0, "straight_error_mm": 0.0, "bent_error_mm": 0.0}
    ph = clear_physics(arm, plant, n_links, True, pressure_map, timestep)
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
