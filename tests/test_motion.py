"""Obstacle motion and imperfect sensing: the schema's errors, the motion's poses, the sensor's corruption."""

import math

import numpy as np
import pytest

from mjsoft.config import Table
from mjsoft.errors import MjsoftError
from mjsoft.motion import Motion, SensingDelay, SensingNoise, motion_from_table, sensing_noise_from_table

FILE = "task.toml"
KEY = "obstacle[0].motion"


def parse(data):
    return motion_from_table(Table(data, FILE, KEY))


def test_linear_moves_at_its_velocity():
    m = parse({"kind": "linear", "velocity": [0.0, -0.02, 0.01]})
    t = np.array([0.0, 1.0, 2.5])
    np.testing.assert_allclose(m.position([0.1, 0.0, 0.4], t),
                               [[0.1, 0.0, 0.4], [0.1, -0.02, 0.41], [0.1, -0.05, 0.425]], atol=1e-15)
    np.testing.assert_allclose(m.position([0.1, 0.0, 0.4], 1.0), [0.1, -0.02, 0.41])


def test_sine_starts_at_the_file_position_and_swings_by_its_amplitude():
    m = parse({"kind": "sine", "amplitude": [0.0, 0.05, 0.0], "period": 4.0, "phase": 0.5})
    p0 = np.array([0.1, 0.0, 0.4])
    np.testing.assert_allclose(m.position(p0, 0.0), p0, atol=1e-15)
    t = np.linspace(0, 8, 801)
    y = m.position(p0, t)[:, 1]
    np.testing.assert_allclose(y, 0.05 * (np.sin(2 * math.pi * t / 4 + 0.5) - math.sin(0.5)), atol=1e-15)
    assert y.max() - y.min() == pytest.approx(0.1, abs=1e-6)
    np.testing.assert_allclose(m.position(p0, 4.0), m.position(p0, 0.0), atol=1e-12)   # one period


def test_waypoints_interpolate_and_hold_after_the_last():
    m = parse({"kind": "waypoints", "waypoints": [[1.0, 0.1, 0.0, 0.4], [3.0, 0.1, -0.1, 0.4], [4, 0.2, -0.1, 0.5]]})
    p = m.position(None, np.array([0.0, 1.0, 2.0, 3.5, 4.0, 10.0]))
    np.testing.assert_allclose(p, [[0.1, 0.0, 0.4], [0.1, 0.0, 0.4], [0.1, -0.05, 0.4], [0.15, -0.1, 0.45],
                                   [0.2, -0.1, 0.5], [0.2, -0.1, 0.5]], atol=1e-15)


def test_a_shifted_obstacle_takes_its_motion_along():
    delta = np.array([0.01, -0.02, 0.005])
    path = parse({"kind": "waypoints", "waypoints": [[0.0, 0.1, 0.0, 0.4], [5.0, 0.1, -0.1, 0.4]]})
    line = parse({"kind": "linear", "velocity": [0.0, -0.02, 0.0]})
    t = np.array([0.0, 2.0, 9.0])
    p0 = np.array([0.1, 0.0, 0.4])
    np.testing.assert_allclose(path.shifted(delta).position(p0 + delta, t), path.position(p0, t) + delta, atol=1e-15)
    np.testing.assert_allclose(line.shifted(delta).position(p0 + delta, t), line.position(p0, t) + delta, atol=1e-15)


@pytest.mark.parametrize("data", [
    {"kind": "linear", "velocity": [0.0, -0.02, 0.0]},
    {"kind": "sine", "amplitude": [0.01, 0.05, 0.0], "period": 4.0, "phase": 1.0},
    {"kind": "waypoints", "waypoints": [[0.0, 0.1, 0.0, 0.4], [5.0, 0.1, -0.1, 0.4]]},
])
def test_to_dict_reads_back_to_the_same_motion(data):
    m = parse(dict(data))
    assert parse(m.to_dict()) == m


@pytest.mark.parametrize("data, key, reason", [
    ({"kind": "spiral"}, "kind", "must be one of linear, sine, waypoints"),
    ({"velocity": [0, 0, 0]}, "kind", "missing required key"),
    ({"kind": "linear", "velocity": [0.0, 0.1]}, "velocity", "must have 3 entries"),
    ({"kind": "linear", "velocity": [0.0, float("nan"), 0.0]}, "velocity", "finite"),
    ({"kind": "linear", "velocity": [0, 0, 0], "amplitude": [0, 0, 0]}, "amplitude", "does not apply to kind"),
    ({"kind": "linear", "velocity": [0, 0, 0], "speed": 1.0}, "speed", "unknown key"),
    ({"kind": "sine", "amplitude": [0, 0.05, 0], "period": 0.0}, "period", "must be positive"),
    ({"kind": "sine", "amplitude": [0, 0.05, 0], "period": -2.0}, "period", "must be positive"),
    ({"kind": "sine", "amplitude": [0, 0.05, 0], "period": 1.0, "phase": float("inf")}, "phase", "finite"),
    ({"kind": "waypoints", "waypoints": [[0, 0, 0, 0.4], [0, 0.1, 0, 0.4]]}, "waypoints", "times must increase"),
    ({"kind": "waypoints", "waypoints": [[2, 0, 0, 0.4], [1, 0.1, 0, 0.4]]}, "waypoints", "times must increase"),
    ({"kind": "waypoints", "waypoints": [[0, 0, 0.4]]}, "waypoints", "row 0 must be [t, x, y, z]"),
    ({"kind": "waypoints", "waypoints": [[0, 0, 0, float("inf")]]}, "waypoints", "finite"),
    ({"kind": "waypoints", "waypoints": []}, "waypoints", "non-empty"),
    ({"kind": "waypoints", "waypoints": [[-1.0, 0, 0, 0.4]]}, "waypoints", "must not be negative"),
])
def test_malformed_motion_tables_are_one_line_errors(data, key, reason):
    with pytest.raises(MjsoftError) as err:
        parse(data)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{FILE}: key '{KEY}.{key}'") and reason in text


def test_sensing_table_defaults_off_and_rejects_bad_values():
    off = sensing_noise_from_table(Table({}, FILE, "sensing"))
    assert off == SensingNoise() and not off.active
    on = sensing_noise_from_table(Table({"noise": 0.002, "latency": 0.05, "dropout": 0.1}, FILE, "sensing"))
    assert (on.noise, on.latency, on.dropout) == (0.002, 0.05, 0.1) and on.active
    for data, key in (({"noise": -0.001}, "noise"), ({"latency": float("inf")}, "latency"),
                      ({"dropout": 1.0}, "dropout"), ({"dropout": "high"}, "dropout")):
        with pytest.raises(MjsoftError, match=rf"^{FILE}: key 'sensing.{key}'"):
            sensing_noise_from_table(Table(data, FILE, "sensing"))


def _readings(n, K=4):
    """Step i's sensed points: every coordinate = i (easy to tell which step a point came from)."""
    return [np.full((K, 3), float(i)) for i in range(n)], np.ones(K, dtype=bool)


def test_off_passes_the_points_through_unchanged():
    delay = SensingDelay(SensingNoise(), control_dt=0.01)
    pts, valid = _readings(3)
    rng = np.random.default_rng(0)
    for p in pts:
        out, v = delay(p, valid, rng)
        np.testing.assert_array_equal(out, p)
        assert v.all()


def test_latency_delivers_the_points_that_many_steps_late():
    delay = SensingDelay(SensingNoise(latency=0.05), control_dt=0.01)
    assert delay.steps == 5
    pts, valid = _readings(12)
    rng = np.random.default_rng(0)
    seen = [delay(p, valid, rng)[0][0, 0] for p in pts]
    assert seen == [0.0] * 6 + [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    delay.reset()
    assert delay(pts[9], valid, rng)[0][0, 0] == 9.0


def test_noise_and_dropout_have_their_statistics_and_follow_the_seed():
    settings = SensingNoise(noise=0.002, dropout=0.2)
    K, n = 50, 400
    points = np.tile([0.1, 0.0, 0.4], (K, 1))
    valid = np.ones(K, dtype=bool)
    valid[:5] = False

    def run(seed):
        delay, rng = SensingDelay(settings, 0.01), np.random.default_rng(seed)
        return [delay(points, valid, rng) for _ in range(n)]

    a, b, c = run(7), run(7), run(8)
    assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(a, b))
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a, c))
    kept = np.array([v for _, v in a])
    assert not kept[:, :5].any()                              # a point the sensor never found stays missing
    assert kept[:, 5:].mean() == pytest.approx(0.8, abs=0.02)
    err = np.concatenate([p[v] - points[v] for p, v in a])
    assert err.mean() == pytest.approx(0.0, abs=5e-5) and err.std() == pytest.approx(0.002, rel=0.03)
    assert all((p[~v] == 0).all() for p, v in a)             # a missing point is zero, not stale


def test_motion_rejects_bad_values_built_in_code():
    with pytest.raises(ValueError):
        Motion("spiral")
    with pytest.raises(ValueError):
        Motion("sine", amplitude=(0, 0.1, 0), period=0.0)
    with pytest.raises(ValueError):
        Motion("waypoints", waypoints=((1.0, 0, 0, 0), (1.0, 0, 0, 0)))
    with pytest.raises(ValueError):
        SensingNoise(dropout=1.0)
