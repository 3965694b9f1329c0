"""Cosserat-rod reference of an arm (PyElastica), independent of the MuJoCo rod.

The whole arm is one PyElastica ``CosseratRod`` (Gazzola et al., R. Soc. open sci. 5:171628, 2018) with
per-element section properties from the :class:`mjsoft.arm.Arm`:

* **Voided section**: the annulus (D, d) less the 3 × ``chambers_per_actuator`` chamber holes, for
  E·A, E·I, G·J, the mass and the rotary inertia alike (:attr:`mjsoft.arm.Arm.sections`, the MuJoCo rod's
  too). The holes sit on a three-fold symmetric pattern at radius r, so the section stays isotropic.
* **Shear**: G = E / (2 (1 + ν)), with Cowper's shear coefficient of a hollow circular tube
  (J. Appl. Mech. 33:335, 1966) for the annulus' ratio m = d/D.
* **Finite strain** is PyElastica's: the section shrinks as an element stretches (incompressible),
  so the force is S σ / e and the couple B κ / e³ (Gazzola 2018, Sec. 2); the chamber holes thin with it
  where the arm's ``material.strain_law`` is "incompressible" (the default).
* **Clamp at the base**: bending lives on the Voronoi domains between element midpoints, so the first
  and last elements straddle the base and the tip (half inside, at half density): the Voronoi domains
  tile exactly [0, L], the base's domain starts at the clamp, and the tip is the last element's midpoint.
  Without that, a clamped first element puts the clamp half an element out (a first-order error).

Pressure: a chamber pressure p on holes of area A at offset r is, at every section of its segment, a
follower tension p·A and couple p·A·r (the end cap's load plus the chamber's side-wall pressure), i.e. a
rest strain and rest curvature of the segment's elements (:func:`pressure_rest_strains`; docs/cosserat.md
gives the model, its ``thinning`` variant and its sources).

Statics by damped relaxation (uniform velocity damping 2 ω1): converged when the tip speed stays below
``SPEED_TOL`` × L per second over ``CALM_CHECKS`` checks ``CHECK_EVERY`` apart. Elements per segment
double from n until n and 2n agree within ``CONVERGED_PCT`` of L (``convergence_mm`` is the difference).

Frames: every result is in the MuJoCo world frame (base at the origin, arm along +z, chamber 1 of every
segment on +x). The issue's ``hanging`` set-up (arm along +x, gravity along −z) is the same problem
rotated by −90° about y: gravity along +x with the arm along +z.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mjsoft.arm import load_arm
from mjsoft.errors import MjsoftError

G = 9.81                   # m/s^2
ELEMENTS = 8               # elements per segment to start with (n); doubled until n and 2n agree
SPEED_TOL = 1.0e-4         # tip speed / L, 1/s
CALM_CHECKS = 3
CHECK_EVERY = 0.02         # s
T_MAX = 10.0               # s of simulated relaxation
CONVERGED_PCT = 0.05       # % of L: largest tip difference between n and 2n elements per segment
MODE_CONVERGED_PCT = 0.2   # %: largest first-mode difference between n and 2n
MAX_DOUBLINGS = 3
COURANT = 0.2              # dt = COURANT · min(element, 2 r_gyration) / sqrt(E/ρ)
TIP_LOAD_FRACTION = 0.1    # standing_tip_load: lateral tip force = this × the arm's weight
PRESSURE_FRACTIONS = (0.25, 0.5, 0.75)
CASES = ("hanging", "standing_tip_load", "pressure", "first_mode")


def _elastica():
    try:
        import elastica
    except ImportError as exc:
        raise MjsoftError("the Cosserat reference needs PyElastica: pip install 'mjsoft[cosserat]'",
                          key="reference") from exc
    return elastica


def section(arm, voided: bool = True) -> list[dict]:
    """The arm's voided section of every segment (:attr:`mjsoft.arm.Arm.sections`): area A (m²), second moment
    I (m⁴), shear coefficient; the stiffness' "EA_area" and "EI_I" are the same, or the full annulus' with
    ``voided=False`` (the MuJoCo rod before it took the voided section)."""
    return [{"area": v.area, "I": v.second_moment, "EA_area": v.area if voided else s.wall_area,
             "EI_I": v.second_moment if voided else s.second_moment, "kappa_shear": v.shear_coefficient}
            for s, v in zip(arm.segments, arm.sections)]


def pressure_rest_strains(EA, EI, force, couple, thinning=False) -> tuple[float, float]:
    """Rest axial strain σ0 and rest curvature κ0 (per rest length) that make PyElastica's elastic stress
    (S σ/e, B κ/e³) equal the chamber's active tension ``force`` = p·A and couple ``couple`` = p·A·r.

    ``thinning``: the hole shrinks with the section (p·A/e at r/√e), then σ0 = p·A/EA exactly.
    """
    if thinning:
        sigma0 = force / EA
        e = 1.0 + sigma0
        return sigma0, couple * e**1.5 / EI
    x = force / EA
    if x >= 1.0:
        raise MjsoftError(f"chamber force {force:.3g} N reaches the section's E·A {EA:.3g} N: no equilibrium "
                          "of the finite-strain rod", key="pressure")
    sigma0 = x / (1.0 - x)
    return sigma0, couple * (1.0 + sigma0) ** 3 / EI


class _Rod:
    """The arm as one Cosserat rod in a PyElastica simulator (module docstring); loads set at build."""

    def __init__(self, arm, n_per_segment, *, gravity=(0.0, 0.0, 0.0), tip_force=(0.0, 0.0, 0.0),
                 tip_couple=(0.0, 0.0, 0.0), pressure=None, thinning=False, damping=None, voided=True):
        ea, E, rho = _elastica(), arm.material.young_modulus, arm.material.density
        Gm = arm.material.shear_modulus
        secs = section(arm, voided)
        # Voronoi domains (bending) tile [0, L]; nodes at their centres, plus one node beyond each end.
        seg_of = np.repeat(np.arange(arm.n_segments), n_per_segment)
        lv = np.array([arm.segments[i].length / n_per_segment for i in seg_of])
        bounds = np.concatenate([[0.0], np.cumsum(lv)])
        s_nodes = np.concatenate([[-lv[0] / 2], 0.5 * (bounds[1:] + bounds[:-1]), [bounds[-1] + lv[-1] / 2]])
        n_el = len(s_nodes) - 1
        pos = np.outer([0.0, 0.0, 1.0], s_nodes)
        le = np.diff(s_nodes)
        # Element j covers half of domain j-1 and half of domain j (the end elements one half only).
        half = np.zeros((n_el, 2))                        # physical lengths inside the element: left, right
        half[1:, 0] = lv / 2
        half[:-1, 1] = lv / 2
        phys = half.sum(axis=1)

        def per_element(key):        # per-domain value -> element mean over its physical halves
            a = np.array([secs[i][key] for i in seg_of])
            return a, (np.concatenate([[a[0]], a]) * half[:, 0] + np.concatenate([a, [a[-1]]]) * half[:, 1]) / phys

        (sec_l, A_el), (inertia, I_el), (_, k_el), (_, EA_el), (EI_v, _) = (
            per_element(k) for k in ("area", "I", "kappa_shear", "EA_area", "EI_I"))
        density_el = rho * phys / le
        rod = ea.CosseratRod.straight_rod(
            n_el, np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), float(s_nodes[-1] - s_nodes[0]),
            np.sqrt(A_el / np.pi), density_el, youngs_modulus=E, shear_modulus=Gm, position=pos)
        # The clamped node sits half an element inside the base: element 0's physical half carries its stretch
        # and shear (the tip element needs no such factor: the tip is its midpoint).
        stiff = np.ones(n_el)
        stiff[0] = le[0] / phys[0]
        for k in range(n_el):
            rod.shear_matrix[:, :, k] = np.diag([k_el[k] * Gm, k_el[k] * Gm, E]) * EA_el[k] * stiff[k]
            J = np.diag([I_el[k], I_el[k], 2 * I_el[k]]) * density_el[k] * le[k]
            rod.mass_second_moment_of_inertia[:, :, k] = J
            rod.inv_mass_second_moment_of_inertia[:, :, k] = np.linalg.inv(J)
        # Voronoi point k (node k+1) is domain k: its compliance is lv/B whatever PyElastica's Voronoi length.
        vor = rod.rest_voronoi_lengths
        for k in range(n_el - 1):
            rod.bend_matrix[:, :, k] = np.diag([E, E, 2 * Gm]) * EI_v[k] * vor[k] / lv[k]
        if pressure is not None:
            self._pressurise(arm, rod, np.asarray(pressure, float), seg_of, lv, half, phys, E, secs, thinning)
        self.rod, self.length = rod, float(bounds[-1])
        # Courant limit of the axial waves (element length) and of the shear-rotation mode (radius of gyration).
        self.dt = COURANT * min(le.min(), 2.0 * math.sqrt(inertia.min() / sec_l.max())) / math.sqrt(E / rho)
        rate = 2.0 * arm.first_mode if damping is None else damping
        # Loads and damping read this dict at every step (free_vibration releases the rod through it).
        self.state = {"gravity": np.asarray(gravity, float), "tip_force": np.asarray(tip_force, float),
                      "tip_couple": np.asarray(tip_couple, float), "damping": math.exp(-rate * self.dt)}
        Loads, Damper = _classes(ea)

        class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
            pass

        sim = Sim()
        sim.append(rod)
        sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
        sim.add_forcing_to(rod).using(Loads, state=self.state)
        sim.dampen(rod).using(Damper, state=self.state)
        sim.finalize()
        self.sim, self.stepper, self.time = sim, ea.PositionVerlet(), np.float64(0.0)

    @staticmethod
    def _pressurise(arm, rod, p, seg_of, lv, half, phys, E, secs, thinning):
        """Rest strains of every segment's elements from its three channel pressures (module docstring)."""
        psi = np.deg2rad([0.0, 120.0, 240.0])
        sig = np.zeros(arm.n_segments)
        kap = np.zeros((arm.n_segments, 2))
        for i, (seg, a) in enumerate(zip(arm.segments, arm.actuator_area)):
            pi = p[3 * i:3 * i + 3]
            force = float(pi.sum() * a)
            # Couple of the chamber forces about the axis: r ψ̂ × F d3 = F r (sin ψ d1 − cos ψ d2).
            c1 = float((pi * np.sin(psi)).sum() * a * seg.actuator_radius)
            c2 = float(-(pi * np.cos(psi)).sum() * a * seg.actuator_radius)
            couple = math.hypot(c1, c2)
            EA, EI = E * secs[i]["EA_area"], E * secs[i]["EI_I"]
            sig[i], k0 = pressure_rest_strains(EA, EI, force, couple, thinning)
            # Elastica's kappa is the rotation d_k -> d_{k+1}: along the couple (a long chamber on +x turns
            # d3 towards -x).
            kap[i] = (c1 * k0 / couple, c2 * k0 / couple) if couple > 0 else (0.0, 0.0)
        left = np.concatenate([[sig[seg_of[0]]], sig[seg_of]])
        right = np.concatenate([sig[seg_of], [sig[seg_of[-1]]]])
        rod.rest_sigma[2] = (left * half[:, 0] + right * half[:, 1]) / phys
        rod.rest_sigma[2, 0] *= phys[0] / rod.rest_lengths[0]      # element 0: only its physical half stretches
        vor = rod.rest_voronoi_lengths
        for k in range(len(lv)):
            rod.rest_kappa[0:2, k] = kap[seg_of[k]] * lv[k] / vor[k]

    def tip(self) -> np.ndarray:
        return self.rod.position_collection[:, -2:].mean(axis=1)

    def tip_speed(self) -> float:
        return float(np.linalg.norm(self.rod.velocity_collection[:, -2:].mean(axis=1)))

    def run(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds / self.dt))):
            self.time = self.stepper.step(self.sim, self.time, self.dt)
        if not np.all(np.isfinite(self.rod.position_collection)):
            raise MjsoftError("the Cosserat rod diverged (non-finite state)", key="reference")

    def relax(self, t_max: float = T_MAX) -> tuple[bool, float]:
        """Damped relaxation to rest (module docstring). Returns (converged, simulated time, s)."""
        calm, t0 = 0, self.time
        while self.time - t0 < t_max and calm < CALM_CHECKS:
            self.run(CHECK_EVERY)
            calm = calm + 1 if self.tip_speed() < SPEED_TOL * self.length else 0
        return calm >= CALM_CHECKS, float(self.time - t0)


_CLASSES: dict = {}


def _classes(ea):
    """PyElastica forcing and damping of the reference, created once elastica is imported."""
    if _CLASSES:
        return _CLASSES["loads"], _CLASSES["damper"]

    class Loads(ea.NoForces):
        """Gravity on every node, a dead tip force and a follower tip couple (material frame of the tip
        element). The tip is the tip element's midpoint: the force acts on the last node, less its moment
        about the midpoint, so the physical half of the tip element carries it and the outer half does not."""

        def __init__(self, state):
            super().__init__()
            self.state = state

        def apply_forces(self, system, time=0.0):
            system.external_forces += np.outer(self.state["gravity"], system.mass)
            system.external_forces[:, -1] += self.state["tip_force"]

        def apply_torques(self, system, time=0.0):
            x = system.position_collection
            lever = np.cross(0.5 * (x[:, -1] - x[:, -2]), self.state["tip_force"])
            system.external_torques[:, -1] += self.state["tip_couple"] - system.director_collection[:, :, -1] @ lever

    class Damper(ea.DamperBase):
        """Uniform exponential velocity damping, factor state["damping"] per step (1: none)."""

        def __init__(self, state, **kwargs):
            super().__init__(**kwargs)
            self.state = state

        def dampen_rates(self, system, time):
            f = self.state["damping"]
            if f != 1.0:
                system.velocity_collection *= f
                system.omega_collection *= f

    _CLASSES.update(loads=Loads, damper=Damper)
    return Loads, Damper


def stepper(arm, n_per_segment: int, **loads):
    """``run(seconds)`` of the loaded rod (the keywords of :func:`static_tip`), for timing it."""
    return _Rod(load_arm(arm), n_per_segment, **loads).run


def static_tip(arm, n_per_segment: int = ELEMENTS, **loads) -> tuple[np.ndarray, dict]:
    """Relaxed tip position (m, (3,)) of the clamped arm under ``loads`` (keywords of the rod: gravity,
    tip_force, tip_couple, pressure (3N,) Pa, thinning), and run facts."""
    t0 = time.perf_counter()
    rod = _Rod(load_arm(arm), n_per_segment, **loads)
    ok, t = rod.relax()
    return rod.tip(), {"converged": ok, "relax_time_s": t, "wall_s": time.perf_counter() - t0,
                       "elements": rod.rod.n_elems, "dt": rod.dt}


def release_force(arm) -> float:
    """Lateral tip force (N) that deflects the arm before a free vibration: 0.01 EI/L², a small amplitude."""
    return 0.01 * arm.material.young_modulus * section(arm)[-1]["I"] / arm.total_length**2


def free_vibration(arm, n_per_segment: int = ELEMENTS, periods: int = 6, voided: bool = True) -> tuple[float, dict]:
    """First bending frequency (Hz) of the clamped arm, gravity off: a small lateral tip force is relaxed,
    then released without damping; the frequency is from the upward zero crossings of the tip's x."""
    t0 = time.perf_counter()
    arm = load_arm(arm)
    w1 = arm.first_mode
    rod = _Rod(arm, n_per_segment, tip_force=(release_force(arm), 0.0, 0.0), voided=voided)
    rod.relax()
    rod.state["tip_force"] = np.zeros(3)
    rod.state["damping"] = 1.0
    samples, times = [], []
    step = 2 * math.pi / w1 / 200
    t_end = rod.time + periods * 2 * math.pi / w1 * 1.3
    while rod.time < t_end:
        rod.run(step)
        samples.append(rod.tip()[0])
        times.append(float(rod.time))
    hz = zero_crossing_frequency(np.array(times), np.array(samples))
    return hz, {"wall_s": time.perf_counter() - t0, "elements": rod.rod.n_elems}


def zero_crossing_frequency(t, x) -> float:
    """Mean frequency (Hz) of x(t) from its first to its last upward zero crossing (linear interpolation)."""
    x = x - x.mean()
    up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    if len(up) < 2:
        return float("nan")
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return float((len(tc) - 1) / (tc[-1] - tc[0]))


def _converged(run, tol, n0):
    """Run ``run(n)`` at n0, 2 n0, ... until two successive results differ by less than ``tol`` (as
    ``run`` measures it). Returns (the finer result, the check)."""
    n, prev, diff = n0, run(n0), float("inf")
    for _ in range(MAX_DOUBLINGS):
        cur = run(2 * n)
        if not cur.get("converged", True):     # a finer rod that does not settle: keep the last check
            return prev, {"elements_per_segment": n, "difference": diff, "ok": False}
        diff, n, prev = cur["diff"](prev), 2 * n, cur
        if diff < tol:
            break
    return cur, {"elements_per_segment": n, "difference": diff, "ok": bool(diff < tol)}


def pressure_vector(arm, level: float, chamber: int = 1) -> np.ndarray:
    """Channel pressures (3N,): ``level`` (Pa) on chamber ``chamber`` of every segment, zero elsewhere."""
    return np.where(np.arange(arm.n_chambers) % 3 == chamber - 1, float(level), 0.0)


def pressure_ceiling(arm) -> float:
    """The pressure cases' ceiling, Pa: the largest pressure the arm's calibrated map asks in the actuator box,
    never above ``pressure_max`` (proto2's regulator allows 300 kPa, four times what its box needs)."""
    from mjsoft.pressure_map import box_ceiling

    return min(arm.pressure_max, box_ceiling(arm, "calibrated"))


def case_loads(arm, case: str, fraction: float = 0.5, chamber: int = 1, thinning: bool | None = None,
               ceiling: float | None = None) -> dict:
    """The loads of a static case, in the MuJoCo world frame (module docstring); the pressure case puts
    ``fraction`` × ``ceiling`` (default :func:`pressure_ceiling`) on chamber ``chamber`` of every segment, the
    wall thinning as the arm's ``material.strain_law`` says (default)."""
    if case == "hanging":
        return {"gravity": (G, 0.0, 0.0)}
    if case == "standing_tip_load":
        return {"gravity": (0.0, 0.0, -G), "tip_force": (TIP_LOAD_FRACTION * arm_weight(arm), 0.0, 0.0)}
    if case == "pressure":
        ceiling = pressure_ceiling(arm) if ceiling is None else ceiling
        thinning = arm.material.strain_law == "incompressible" if thinning is None else thinning
        return {"pressure": pressure_vector(arm, fraction * ceiling, chamber), "thinning": thinning}
    raise MjsoftError(f"must be one of {', '.join(CASES)}; got {case!r}", key="case")


def arm_weight(arm) -> float:
    """Weight of the voided tube, N."""
    return G * arm.material.density * sum(s["area"] * seg.length for s, seg in zip(section(arm), arm.segments))


def reference(arm, case: str, *, n_per_segment: int = ELEMENTS, **kw) -> dict:
    """The Cosserat reference of one case (``hanging``, ``standing_tip_load``, ``pressure`` (``fraction`` of
    ``pressure_max``, ``chamber``, ``thinning``, ``ceiling``), ``first_mode``), converged by doubling the
    elements; ``voided=False`` takes the stiffness from the full annulus (the MuJoCo rod's before it took the
    voided section).

    Returns:
        ``reference_tip_m`` [x, y, z] (statics) or ``reference_hz`` (first_mode), the loads, the
        convergence check (``convergence_mm`` / ``convergence_pct``, the elements) and ``wall_s``.
    """
    arm, t0, voided = load_arm(arm), time.perf_counter(), kw.pop("voided", True)
    L = arm.total_length
    if case == "first_mode":
        def run(n):
            hz, info = free_vibration(arm, n, voided=voided)
            return {"hz": hz, **info, "diff": lambda o, hz=hz: abs(hz - o["hz"]) / hz * 100.0}

        res, chk = _converged(run, MODE_CONVERGED_PCT, n_per_segment)
        return {"case": case, "reference_hz": res["hz"],
                "reference_damping_ratio": arm.material.loss_factor / 2,     # the material's, at any mode
                "convergence_pct": chk["difference"], "converged": chk["ok"],
                "elements_per_segment": chk["elements_per_segment"], "wall_s": time.perf_counter() - t0,
                "wall_s_finest": res["wall_s"]}
    loads = case_loads(arm, case, **kw) | {"voided": voided}

    def run(n):
        tip, info = static_tip(arm, n, **loads)
        return {"tip": tip, **info, "diff": lambda o, tip=tip: float(np.linalg.norm(tip - o["tip"])) / L * 100.0}

    res, chk = _converged(run, CONVERGED_PCT, n_per_segment)
    out = {"case": case, "reference_tip_m": res["tip"].tolist(), "convergence_mm": chk["difference"] * L * 10.0,
           "convergence_pct": chk["difference"], "converged": chk["ok"] and res["converged"],
           "elements_per_segment": chk["elements_per_segment"], "wall_s": time.perf_counter() - t0,
           "wall_s_finest": res["wall_s"],
           "loads": {k: (v if isinstance(v, bool) else np.asarray(v).tolist()) for k, v in loads.items()}}
    if case == "pressure":
        out.update(fraction=kw.get("fraction", 0.5), pressure_pa=float(loads["pressure"].max()),
                   ceiling_pa=float(loads["pressure"].max() / kw.get("fraction", 0.5)))
    return out


def reference_all(arm, fractions=PRESSURE_FRACTIONS, **kw) -> list[dict]:
    """Every case of one arm (pressure at each of ``fractions`` of ``pressure_max``)."""
    out = [reference(arm, "hanging"), reference(arm, "standing_tip_load")]
    out += [reference(arm, "pressure", fraction=f, **kw) for f in fractions]
    return out + [reference(arm, "first_mode")]
