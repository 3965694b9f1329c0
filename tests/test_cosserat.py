"""The Cosserat reference (mjsoft.cosserat) against closed-form rods: the large-deflection elastica under a
tip load, pure bending under a tip couple, axial stretch; and the pressure model's rest strains."""

import math

import numpy as np
import pytest

pytest.importorskip("elastica")

from elastica_reference import elastica_tip  # noqa: E402

from mjsoft import cosserat  # noqa: E402
from mjsoft.arm import Arm, Material, Segment  # noqa: E402
from mjsoft.section import cowper_shear_coefficient  # noqa: E402

N = 12   # elements per segment


def _rod_arm(length=0.25, segments=1):
    """A slender tube with small chamber holes (the voided section is what the reference uses)."""
    seg = Segment(length=length / segments, actuator_radius=0.0035, l_min=0.0, l_max=0.01, outer_diameter=0.01,
                  inner_diameter=0.004, chamber_diameter=0.001)
    return Arm(name="rod", segments=(seg,) * segments, material=Material(young_modulus=5e6, density=1000.0,
                                                                           poisson_ratio=0.49))


def _EI_EA(arm):
    s = cosserat.section(arm)[0]
    E = arm.material.young_modulus
    return E * s["I"], E * s["area"]


def test_voided_section_is_isotropic_and_below_the_annulus():
    arm = _rod_arm()
    s = cosserat.section(arm)[0]
    seg = arm.segments[0]
    assert s["area"] == pytest.approx(seg.wall_area - 3 * seg.chamber_area) == arm.sections[0].area
    assert s["I"] < seg.second_moment and s["I"] == arm.sections[0].second_moment
    # Cowper's coefficient: 6(1+ν)/(7+6ν) for a solid section (m = 0), about 0.53 for a thin-walled tube.
    assert cowper_shear_coefficient(1.0, 0.0, 0.3) == pytest.approx(6 * 1.3 / 8.8)
    assert cowper_shear_coefficient(1.0, 0.999, 0.3) == pytest.approx(0.53, abs=0.01)


def test_cantilever_tip_load_matches_the_large_deflection_elastica():
    arm = _rod_arm()
    L = arm.total_length
    EI, _ = _EI_EA(arm)
    F = 3.0 * EI / L**2                      # F L²/EI = 3: the tip turns by about 70°
    x, z = elastica_tip(L, EI, F)
    tip, info = cosserat.static_tip(arm, N, tip_force=(F, 0.0, 0.0))
    assert info["converged"]
    assert x > 0.5 * L                       # a large deflection, far from linear beam theory's F L³/3EI = L
    # 0.3 % of L: the clamp half an element out would miss by about 3 %, linear theory by 70 %.
    assert np.hypot(tip[0] - x, tip[2] - z) < 0.003 * L
    assert abs(tip[1]) < 1e-9


def test_pure_bending_under_a_tip_couple_is_an_arc_of_curvature_M_over_EI():
    arm = _rod_arm()
    L = arm.total_length
    EI, _ = _EI_EA(arm)
    kappa = 1.5 / L
    tip, info = cosserat.static_tip(arm, N, tip_couple=(0.0, kappa * EI, 0.0))
    assert info["converged"]
    arc = np.array([(1 - math.cos(kappa * L)) / kappa, 0.0, math.sin(kappa * L) / kappa])
    assert np.linalg.norm(tip - arc) < 0.002 * L


def test_axial_stretch_is_F_L_over_EA():
    arm = _rod_arm(segments=2)               # the segment joint must not add compliance
    L = arm.total_length
    _, EA = _EI_EA(arm)
    F = 1e-3 * EA
    tip, info = cosserat.static_tip(arm, N, tip_force=(0.0, 0.0, F))
    assert info["converged"]
    # PyElastica's finite-strain law gives ΔL/L = x/(1 − x), x = F/EA: 0.1 % above F L/EA here.
    assert tip[2] - L == pytest.approx(F * L / EA, rel=0.005)


def test_pressure_bends_each_segment_into_its_closed_form_arc():
    arm = _rod_arm(segments=2)
    EI, EA = _EI_EA(arm)
    seg = arm.segments[0]
    p = 0.1 * EA / (arm.actuator_area[0] * 3)
    sigma0, k0 = cosserat.pressure_rest_strains(EA, EI, p * arm.actuator_area[0],
                                                p * arm.actuator_area[0] * seg.actuator_radius)
    tip, info = cosserat.static_tip(arm, N, pressure=cosserat.pressure_vector(arm, p))
    # Two arcs of length L0 (1 + σ0), curvature k0 / (1 + σ0) per stretched length, bending away from +x.
    phi = k0 * seg.length
    rho = seg.length * (1 + sigma0) / phi
    x = -rho * (1 - math.cos(2 * phi))
    z = rho * math.sin(2 * phi)
    assert np.hypot(tip[0] - x, tip[2] - z) < 0.002 * arm.total_length


def test_pressure_rest_strains():
    # Without thinning the finite-strain rod balances p·A = EA σ/(1 + σ); with it, σ0 = p·A/EA exactly.
    s, k = cosserat.pressure_rest_strains(10.0, 2.0, 2.5, 0.5)
    assert 10.0 * s / (1 + s) == pytest.approx(2.5)
    assert 2.0 * k / (1 + s) ** 3 == pytest.approx(0.5)
    s, k = cosserat.pressure_rest_strains(10.0, 2.0, 2.5, 0.5, thinning=True)
    assert s == pytest.approx(0.25)
    with pytest.raises(cosserat.MjsoftError, match="no equilibrium"):
        cosserat.pressure_rest_strains(10.0, 2.0, 10.0, 0.5)


def test_zero_crossing_frequency():
    t = np.linspace(0.0, 3.0, 3001)
    assert cosserat.zero_crossing_frequency(t, np.sin(2 * np.pi * 2.3 * t + 0.4)) == pytest.approx(2.3, rel=1e-4)


def test_without_pyelastica_one_line_says_how_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "elastica", None)
    with pytest.raises(cosserat.MjsoftError, match=r"pip install 'mjsoft\[cosserat\]'"):
        cosserat.static_tip(_rod_arm(), N)


def test_mujoco_side_of_the_hanging_case_shares_the_reference_frame():
    from mjsoft import validate_cases

    r = validate_cases.compare("proto2", "hanging")
    mj, ref = np.array(r["mujoco_tip_m"]), np.array(r["reference_tip_m"])
    assert r["converged"] and r["convergence_pct"] < cosserat.CONVERGED_PCT and r["mujoco_steady"]
    assert r["tip_error_mm"] == pytest.approx(np.linalg.norm(mj - ref) * 1e3)
    # Both sag along +x (gravity) by about a third of the length: the same section, shear and clamp.
    for tip in (mj, ref):
        assert 0.2 < tip[0] / 0.094 < 0.4 and abs(tip[1]) < 1e-6
    assert r["tip_error_pct_length"] < 0.5
