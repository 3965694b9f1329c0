"""Arm definitions: shipped arms load, every kind of bad file is one clear MjsoftError."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from mjsoft import MjsoftError, available_arms, load_arm
from mjsoft.cli import main

GOOD = """\
name = "my_arm"
segments = 3
base = "fixed"
[segment]
length = 0.15
actuator_radius = 0.009
l_min = 0.0
l_max = 0.044
outer_diameter = 0.023
inner_diameter = 0.009
chamber_diameter = 0.0045
[material]
young_modulus = 5e6
density = 1070.0
poisson_ratio = 0.49
"""


def write(tmp_path, text, name="arm.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_shipped_arms():
    assert {"sim3", "proto2"} <= set(available_arms())
    sim3, proto2 = load_arm("sim3"), load_arm("proto2")
    assert sim3.n_segments == 3 and sim3.n_chambers == 9 and sim3.total_length == pytest.approx(0.45)
    assert proto2.n_segments == 2 and proto2.actuation.chambers_per_actuator == 2
    np.testing.assert_allclose(proto2.L0, [0.047, 0.047])
    assert proto2.segments[0].outer_diameter == 0.023


def test_frozen_and_derived():
    arm = load_arm("sim3")
    with pytest.raises(AttributeError):
        arm.name = "x"
    planar = arm.with_base("planar")
    assert planar.n_action == 11 and arm.n_action == 9
    np.testing.assert_allclose(arm.l_mid, 0.022)
    seg = arm.segments[0]
    assert seg.wall_area == pytest.approx(np.pi / 4 * (0.023**2 - 0.009**2))


def test_sim3_stands_under_gravity():
    # Greenhill: a tube buckles under its own weight beyond L_c = (7.837 EI / (rho g A))^(1/3).
    arm = load_arm("sim3")
    seg = arm.segments[0]
    Lc = (7.837 * arm.material.young_modulus * seg.second_moment
          / (arm.material.density * 9.81 * seg.wall_area)) ** (1 / 3)
    assert Lc > arm.total_length


def test_one_parameter_object_for_bounds_and_rig_settings(tmp_path):
    arm = load_arm(write(tmp_path, GOOD))
    act = arm.actuation
    assert (arm.base_range, act.pressure_map, act.slew_rate, act.period) == (1.0, "calibrated", 1.0e6, 0.02)
    for name in ("sim3", "proto2"):         # the shipped files spell the defaults out
        shipped = load_arm(name)
        act = shipped.actuation
        assert (shipped.base_range, act.pressure_map, act.slew_rate, act.period) == (1.0, "calibrated", 1e6, 0.02)
    lo, hi = arm.action_bounds
    np.testing.assert_array_equal(lo, arm.q_min)
    np.testing.assert_array_equal(hi, arm.q_max)
    text = GOOD.replace('base = "fixed"', 'base = "planar"\nbase_range = 0.4') + (
        '[actuation]\npressure_map = "paper"\nslew_rate = 2e5\nperiod = 0.05\n')
    planar = load_arm(write(tmp_path, text))
    lo, hi = planar.action_bounds
    assert lo.shape == hi.shape == (planar.n_action,)
    np.testing.assert_array_equal(hi[:2], [0.4, 0.4])
    np.testing.assert_array_equal(lo[:2], [-0.4, -0.4])
    np.testing.assert_array_equal(hi[2:], planar.q_max)
    assert (planar.actuation.pressure_map, planar.actuation.slew_rate, planar.actuation.period) == ("paper", 2e5, 0.05)
    assert planar.with_base("fixed").action_bounds[0].shape == (9,)


def test_overrides(tmp_path):
    p = write(tmp_path, GOOD + "[[segment_overrides]]\nindex = 3\nlength = 0.1\nl_max = 0.03\n")
    arm = load_arm(p)
    np.testing.assert_allclose(arm.L0, [0.15, 0.15, 0.1])
    np.testing.assert_allclose(arm.q_max[-3:], 0.03)


BAD = [
    ("", "name", "missing"),
    ('name = "x"\n', "segments", "missing"),
    (GOOD.replace("length = 0.15", "lenght = 0.15"), "segment.length", "missing"),
    (GOOD + "colour = 'red'\n", "material.colour", "unknown key"),
    ("colour = 'red'\n" + GOOD, "colour", "unknown key"),
    (GOOD.replace("segments = 3", 'segments = "3"'), "segments", "integer"),
    (GOOD.replace("length = 0.15", "length = -0.15"), "segment.length", "positive"),
    (GOOD.replace("l_min = 0.0", "l_min = 0.05"), "segment.l_min", "below l_max"),
    (GOOD.replace("actuator_radius = 0.009", "actuator_radius = 0.011"), "segment.actuator_radius", "wall"),
    (GOOD.replace("young_modulus = 5e6", "young_modulus = nan"), "material.young_modulus", "finite"),
    (GOOD.replace("density = 1070.0", "density = inf"), "material.density", "finite"),
    (GOOD.replace('base = "fixed"', 'base = "wheeled"'), "base", "one of"),
    (GOOD.replace("poisson_ratio = 0.49", "poisson_ratio = 0.7"), "material.poisson_ratio", "[0, 0.5)"),
    (GOOD.replace("poisson_ratio = 0.49", "poisson_ratio = 0.49\nloss_factor = -0.1"), "material.loss_factor",
     "positive"),
    (GOOD.replace("poisson_ratio = 0.49", "poisson_ratio = 0.49\nloss_factor = 3.0"), "material.loss_factor",
     "must not exceed 2"),
    (GOOD.replace("poisson_ratio = 0.49", "poisson_ratio = 0.49\nstrain_law = \"rubbery\""), "material.strain_law",
     "incompressible"),
    (GOOD.replace('base = "fixed"', 'base = "fixed"\nshear = "maybe"'), "shear", "auto"),
    (GOOD.replace("inner_diameter = 0.009", "inner_diameter = 0.03"), "segment.inner_diameter", "smaller"),
    (GOOD + "[[segment_overrides]]\nindex = 5\n", "segment_overrides[0].index", "1..3"),
    (GOOD + "[[segment_overrides]]\nindex = 1\nl_max = -1.0\n", "segment_overrides[0].l_min", "below"),
    ("name = [\n", None, "not valid TOML"),
    (GOOD.replace("length = 0.15", "length = 1e308"), "segment.length", "must not exceed"),
    (GOOD.replace("length = 0.15", "length = " + "9" * 400), "segment.length", "finite"),
    (GOOD.replace("segments = 3", "segments = " + "9" * 400), "segments", ""),
    (GOOD.replace('base = "fixed"', "base_range = 0.0"), "base_range", "positive"),
    (GOOD.replace('base = "fixed"', "base_range = 50.0"), "base_range", "must not exceed"),
    (GOOD + '[actuation]\npressure_map = "linear"\n', "actuation.pressure_map", "one of paper, calibrated"),
    (GOOD + "[actuation]\nslew_rate = -1.0\n", "actuation.slew_rate", "positive"),
    (GOOD + "[actuation]\nslew_rate = nan\n", "actuation.slew_rate", "finite"),
    (GOOD + "[actuation]\nperiod = 0.5\n", "actuation.period", "must not exceed 0.1 s"),
    (GOOD + "[actuation]\nperiod = 0\n", "actuation.period", "positive"),
    (GOOD + "[actuation]\nslew = 1.0\n", "actuation.slew", "unknown key"),
]


@pytest.mark.parametrize("text,key,reason", BAD)
def test_bad_files(tmp_path, text, key, reason):
    p = write(tmp_path, text)
    with pytest.raises(MjsoftError) as info:
        load_arm(p)
    msg = str(info.value)
    assert str(p) in msg and reason in msg
    if key:
        assert f"'{key}'" in msg
    assert "\n" not in msg


def test_files_that_are_not_utf8_text_are_one_line_errors(tmp_path):
    for data in (GOOD.replace("my_arm", "m\xe9").encode("latin-1"), bytes(range(256))):
        p = tmp_path / "arm.toml"
        p.write_bytes(data)
        with pytest.raises(MjsoftError, match="not valid TOML") as info:
            load_arm(p)
        assert str(p) in str(info.value) and "\n" not in str(info.value)


def test_a_bare_name_is_always_the_shipped_arm(tmp_path, monkeypatch):
    (tmp_path / "sim3").write_text("not an arm\n")
    monkeypatch.chdir(tmp_path)
    assert load_arm("sim3").n_segments == 3
    with pytest.raises(MjsoftError, match="not valid TOML"):
        load_arm("./sim3")


def test_cli_summary_uses_the_limits(tmp_path, capsys):
    # Chambers that cannot reach l = 0: the straight tip is at the limits, the start at l_min.
    p = write(tmp_path, GOOD.replace("l_min = 0.0", "l_min = 0.01"))
    assert main(["arm", str(p)]) == 0
    import json

    info = json.loads(capsys.readouterr().out)
    assert info["straight_tip_m"][2] == pytest.approx(3 * 0.16) == info["start_tip_m"][2]
    assert info["reach_m"] == pytest.approx(3 * (0.15 + 0.044))


def test_unknown_name():
    with pytest.raises(MjsoftError, match="no such arm"):
        load_arm("nonexistent_arm")


def test_cli_bad_file_one_line_exit_2(tmp_path, capsys):
    p = write(tmp_path, GOOD.replace("l_max = 0.044", "l_max = -0.044"))
    assert main(["arm", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "segment.l_min" in err and "Traceback" not in err


def test_cli_subprocess_no_traceback(tmp_path):
    p = write(tmp_path, "name = 1\n")
    res = subprocess.run([sys.executable, "-m", "mjsoft.cli", "arm", str(p)], capture_output=True, text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr and "'name'" in res.stderr


def test_the_arm_names_its_pressure_map(tmp_path):
    from mjsoft.pressure_map import MAPS, get_map

    assert get_map(load_arm("proto2")).name == "calibrated"
    paper_arm = load_arm(write(tmp_path, GOOD + '[actuation]\npressure_map = "paper"\n'))
    m = get_map(paper_arm)
    assert m.name == "paper" and set(MAPS) == {"paper", "calibrated"}
    np.testing.assert_allclose(m.gain, paper_arm.pressure_gain)
    assert get_map(paper_arm, m) is m                      # a map object is used as it is
    with pytest.raises(MjsoftError, match="'pressure_map'.*one of paper, calibrated"):
        get_map(paper_arm, "linear")
