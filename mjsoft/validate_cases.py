"""The MuJoCo rod on the Cosserat reference's cases (:mod:`mjsoft.cosserat`), side by side.

Every case runs the pressure plant (a passive rod at zero pressure: no length servo holds the chambers),
the arm alone without floor, in the same world frame as the reference (base at the origin, arm along
+z, chamber 1 on +x):

* ``hanging``: gravity along +x (the arm along +x under gravity −z, rotated);
* ``standing_tip_load``: gravity −z and a lateral tip force along +x, applied at the tip site
  (``xfrc_applied`` on the tip body, its moment about the body's centre of mass refreshed every 10 ms);
* ``pressure``: gravity off, the channel pressures written directly (a constant map behind the plant's
  ``pressure_map`` hook), chamber 1 of every segment at a fraction of ``pressure_max``;
* ``first_mode``: gravity off, the rod relaxed under a small lateral tip force, then released with its
  joint damping off; the frequency from the upward zero crossings of the tip's x (as the reference).
  The rod's damping is stiffness-proportional (joint damping = β × joint stiffness), so every mode's
  damping ratio is ζ = β ω / 2; ``damping_ratio`` is that of the measured first mode.

Statics settle by :func:`mjsoft.validate.settle`'s rule.
"""

from __future__ import annotations

import time

import numpy as np

from mjsoft import cosserat
from mjsoft.arm import load_arm


class _ConstantMap:
    """A pressure map that ignores the command: the plant applies ``p`` (Pa, (3N,)) as it is."""

    def __init__(self, n):
        self.p = np.zeros(n)

    def pressure(self, q):
        return self.p.copy()

    def length(self, p):
        return np.zeros_like(np.asarray(p, dtype=float))


def _physics(arm, gravity, links_per_segment, relax=False):
    """The pressure plant behind a constant map; ``relax``: joint damping × 1/η, the first mode at ζ = ½
    (statics do not depend on the damping, and a lightly damped rod rings past the steady rule)."""
    from mjsoft.physics import SoftArmPhysics
    from mjsoft.scene import Scene

    pmap = _ConstantMap(arm.n_chambers)
    ph = SoftArmPhysics.build(arm.with_base("fixed"), Scene(floor=False), plant="pressure",
                              links_per_segment=links_per_segment, gravity=True, pressure_map=pmap)
    ph.model.opt.gravity[:] = gravity
    if relax:
        ph.model.dof_damping[:] /= arm.material.loss_factor
    ph.reset()
    return ph, pmap


def _hold_tip_force(ph, force, t_max=8.0):
    """Settle with a dead force (N, (3,)) at the tip site; returns steady."""
    from mjsoft.validate import settle

    m = ph.model.ptr
    tip = m.site("tip").id
    body = m.site_bodyid[tip]
    t0 = ph.data.time
    while ph.data.time - t0 < t_max:
        ph.tip_position()
        arm_ = ph.data.site_xpos[tip] - ph.data.xipos[body]
        ph.data.xfrc_applied[body, :3] = force
        ph.data.xfrc_applied[body, 3:] = np.cross(arm_, force)
        steady, _ = settle(ph, t_max=0.05)
        if steady:
            return True
    return False


def mujoco_tip(arm, case: str, *, links_per_segment=None, fraction=0.5, chamber=1,
               ceiling=None) -> tuple[np.ndarray, dict]:
    """Steady tip (m, (3,)) of the MuJoCo rod in a static case, and run facts."""
    from mjsoft.validate import settle

    arm = load_arm(arm)
    t0 = time.perf_counter()
    loads = cosserat.case_loads(arm, case, fraction=fraction, chamber=chamber, ceiling=ceiling) \
        if case == "pressure" else cosserat.case_loads(arm, case)
    ph, pmap = _physics(arm, loads.get("gravity", (0.0, 0.0, 0.0)), links_per_segment, relax=True)
    if case == "pressure":
        pmap.p = loads["pressure"]
        ph.set_command(np.zeros(arm.n_action))
    if "tip_force" in loads:
        steady = _hold_tip_force(ph, np.asarray(loads["tip_force"], float))
    else:
        steady, _ = settle(ph)
    return ph.tip_position(), {"steady": bool(steady), "status": ph.status, "wall_s": time.perf_counter() - t0,
                               "links_per_segment": ph.links_per_segment}


def mujoco_first_mode(arm, *, links_per_segment=None, periods: int = 6) -> dict:
    """First bending frequency (Hz) of the undamped MuJoCo rod and its damping ratio with the joint damping."""
    arm = load_arm(arm)
    t0 = time.perf_counter()
    ph, _ = _physics(arm, (0.0, 0.0, 0.0), links_per_segment)
    _hold_tip_force(ph, np.array([cosserat.release_force(arm), 0.0, 0.0]))
    m = ph.model.ptr
    slide = m.joint("seg1_link1_ax")
    beta = float(m.dof_damping[slide.dofadr[0]] / m.jnt_stiffness[slide.id])
    m.dof_damping[:] = 0.0
    ph.data.xfrc_applied[:] = 0.0
    w1 = arm.first_mode
    dt = m.opt.timestep
    n_sub = max(1, round(2 * np.pi / w1 / 200 / dt))
    t, x = [], []
    for _ in range(int(periods * 1.3 * 200)):
        ph.step(n_sub)
        t.append(ph.data.time)
        x.append(ph.tip_position()[0])
    hz = cosserat.zero_crossing_frequency(np.array(t), np.array(x))
    return {"mujoco_hz": hz, "damping_ratio": beta * 2 * np.pi * hz / 2, "damping_beta_s": beta,
            "status": ph.status, "wall_s": time.perf_counter() - t0}


def compare(arm, case: str, *, links_per_segment=None, **kw) -> dict:
    """One case, MuJoCo against the converged Cosserat reference (the JSON keys of ``validate``)."""
    arm = load_arm(arm)
    ref = cosserat.reference(arm, case, **kw)
    if case == "first_mode":
        mj = mujoco_first_mode(arm, links_per_segment=links_per_segment)
        err = (mj["mujoco_hz"] - ref["reference_hz"]) / ref["reference_hz"] * 100.0
        return {**ref, **mj, "error_pct": err, "mujoco_wall_s": mj.pop("wall_s"),
                "reference_wall_s": ref["wall_s"]}
    tip, info = mujoco_tip(arm, case, links_per_segment=links_per_segment,
                           **{k: v for k, v in kw.items() if k in ("fraction", "chamber", "ceiling")})
    err = float(np.linalg.norm(tip - np.array(ref["reference_tip_m"])))
    out = {**ref, "mujoco_tip_m": tip.tolist(), "tip_error_mm": err * 1e3,
           "tip_error_pct_length": err / arm.total_length * 100.0, "mujoco_steady": info["steady"],
           "mujoco_status": info["status"], "links_per_segment": info["links_per_segment"],
           "mujoco_wall_s": info["wall_s"], "reference_wall_s": ref["wall_s"]}
    out.pop("wall_s")
    return out


def compare_all(arm, *, links_per_segment=None, fractions=cosserat.PRESSURE_FRACTIONS, ceiling=None) -> list[dict]:
    """Every case of one arm: hanging, standing tip load, pressure at each fraction of ``ceiling`` (default
    ``pressure_max``), first mode."""
    out = [compare(arm, "hanging", links_per_segment=links_per_segment),
           compare(arm, "standing_tip_load", links_per_segment=links_per_segment)]
    out += [compare(arm, "pressure", links_per_segment=links_per_segment, fraction=f, ceiling=ceiling)
            for f in fractions]
    return out + [compare(arm, "first_mode", links_per_segment=links_per_segment)]


def print_table(arm_name: str, rows: list[dict]) -> None:
    """One line per case."""
    for r in rows:
        name = r["case"] + (f" {r['fraction']:g}" if "fraction" in r else "")
        if r["case"] == "first_mode":
            print(f"{arm_name:7s} {name:20s} mujoco {r['mujoco_hz']:.3f} Hz  reference {r['reference_hz']:.3f} Hz  "
                  f"error {r['error_pct']:+.2f} %  zeta {r['damping_ratio']:.2f}  "
                  f"(ref conv {r['convergence_pct']:.3f} %, {r['elements_per_segment']} el/seg)  "
                  f"wall mujoco {r['mujoco_wall_s']:.2f} s "
                  f"reference {r['reference_wall_s']:.1f} s", flush=True)
        else:
            print(f"{arm_name:7s} {name:20s} mujoco {np.round(r['mujoco_tip_m'], 4)}  reference "
                  f"{np.round(r['reference_tip_m'], 4)}  error {r['tip_error_mm']:.2f} mm "
                  f"({r['tip_error_pct_length']:.3f} %)  (ref conv {r['convergence_mm']:.3f} mm, "
                  f"{r['elements_per_segment']} el/seg)  wall mujoco {r['mujoco_wall_s']:.2f} s "
                  f"reference {r['reference_wall_s']:.1f} s", flush=True)


def _real_time(run, sim_seconds: float) -> float:
    """Simulated seconds per wall second of ``run(sim_seconds)``."""
    t0 = time.perf_counter()
    run(sim_seconds)
    return sim_seconds / (time.perf_counter() - t0)


def speed_at_accuracy(arm, case: str = "hanging", *, links=(3, 5, 8, 12), elements=(2, 4, 8)) -> dict:
    """Both rods at several resolutions on a static case: the tip error against the converged reference and the
    speed (× real time of the loaded rod's dynamics), side by side (``mjsoft bench model --reference cosserat``)."""
    arm = load_arm(arm)
    ref = cosserat.reference(arm, case)
    target = np.array(ref["reference_tip_m"])
    loads = cosserat.case_loads(arm, case)
    rows = []
    for n in links:
        tip, _ = mujoco_tip(arm, case, links_per_segment=n)
        ph, _ = _physics(arm, loads.get("gravity", (0.0, 0.0, 0.0)), n)
        rt = _real_time(lambda s, ph=ph: ph.step(round(s / ph.model.opt.timestep)), 2.0)
        rows.append({"solver": "mujoco", "resolution": n, "tip_error_mm": float(np.linalg.norm(tip - target)) * 1e3,
                     "x_real_time": rt})
    for n in elements:
        tip, _ = cosserat.static_tip(arm, n, **loads)
        rows.append({"solver": "cosserat", "resolution": n, "tip_error_mm": float(np.linalg.norm(tip - target)) * 1e3,
                     "x_real_time": _real_time(cosserat.stepper(arm, n, **loads), 0.05)})
    return {"arm": arm.name, "case": case, "reference_elements_per_segment": ref["elements_per_segment"],
            "rows": rows}


def print_speed(r: dict) -> None:
    """The speed table, then each MuJoCo row against the fastest Cosserat rod at least as accurate."""
    print(f"{r['arm']} {r['case']}: tip error against the Cosserat rod at {r['reference_elements_per_segment']} "
          "elements/segment (converged)")
    print(f"  {'solver':9s} {'per seg':>7s} {'tip err mm':>10s} {'x real':>8s}")
    for row in r["rows"]:
        print(f"  {row['solver']:9s} {row['resolution']:7d} {row['tip_error_mm']:10.3f} {row['x_real_time']:8.2f}")
    cos = [row for row in r["rows"] if row["solver"] == "cosserat"]
    for row in (x for x in r["rows"] if x["solver"] == "mujoco"):
        better = [c for c in cos if c["tip_error_mm"] <= row["tip_error_mm"]]
        if better:
            c = max(better, key=lambda c: c["x_real_time"])
            ratio = row["x_real_time"] / c["x_real_time"]
            print(f"  mujoco {row['resolution']} links ({row['tip_error_mm']:.3f} mm): {ratio:.1f}x the Cosserat rod "
                  f"at {c['resolution']} elements ({c['tip_error_mm']:.3f} mm)")
        else:
            print(f"  mujoco {row['resolution']} links ({row['tip_error_mm']:.3f} mm): no Cosserat row is as accurate")
