"""Sensing filter: off (not even built) for noise-free sensing, and what it does to noisy, late, missing points."""

import tomllib

import numpy as np

from mjsoft import load_arm
from mjsoft.navigation import MFIParams, MFIPolicy, Sensing
from mjsoft.navigation.sense_filter import ALPHA, HOLD, SenseFilter


def test_noise_free_sensing_builds_no_filter_and_declared_noise_does():
    arm = load_arm("sim3")
    assert MFIPolicy(arm, sensing=Sensing())._filter is None
    assert MFIPolicy(arm, sensing=Sensing(noise=0.002), params={"sense_filter": False})._filter is None
    assert MFIPolicy(arm, sensing=Sensing(noise=0.002))._filter is None             # off by default
    noisy = MFIPolicy(arm, sensing=Sensing(noise=0.002, latency=0.05), params={"sense_filter": True})
    # margin: 3 sigma of the filtered noise + one latency at v_body_max
    expect = 3 * 0.002 * np.sqrt(ALPHA / (2 - ALPHA)) + 0.05 * MFIParams().v_body_max
    assert noisy._filter is not None and np.isclose(noisy._margin, expect)


def test_filter_cuts_the_noise_on_a_slowly_sliding_point_and_follows_it():
    """A sensed point sliding at 0.2 mm/step with 2 mm noise per coordinate: the filtered error is well
    below the raw one (the low-pass' lag included)."""
    rng = np.random.default_rng(0)
    f = SenseFilter(Sensing(noise=0.002), v_body_max=0.05)
    truth = np.array([[0.0002 * k, 0.0, 0.05] for k in range(400)])
    raw_err, filt_err = [], []
    for k, x in enumerate(truth):
        z = x + rng.normal(0.0, 0.002, 3)
        est, valid = f(z[None, :], np.array([True]), np.zeros((1, 3)))
        assert valid[0]
        if k > 20:
            raw_err.append(np.linalg.norm(z - x))
            filt_err.append(np.linalg.norm(est[0] - x))
    assert np.mean(filt_err) < 0.6 * np.mean(raw_err)


def test_dropped_points_are_held_a_few_steps_and_a_far_jump_restarts_the_estimate():
    f = SenseFilter(Sensing(noise=0.001, dropout=0.1), v_body_max=0.05)
    p = np.array([[0.0, 0.0, 0.1], [0.0, 0.0, 0.2]])
    q = np.zeros((2, 3))
    f(p, np.array([True, True]), q)
    gone = np.array([p[0], [np.nan] * 3])
    for _ in range(HOLD):
        est, valid = f(gone, np.array([True, False]), q)
        assert valid.all()
        np.testing.assert_array_equal(est, p)                         # the missing one held at its estimate
    _, valid = f(gone, np.array([True, False]), q)
    assert not valid[1]                                               # held too long: not sensed
    far = p + np.array([0.05, 0.0, 0.0])
    est, valid = f(far, np.array([True, True]), q)
    np.testing.assert_array_equal(est, far)                           # another obstacle: taken at once
    assert valid.all()


def test_a_point_a_hair_from_its_query_keeps_the_last_trusted_direction():
    """Inside an inflated obstacle the sensor reports a point 1 um from the query point: with 2 mm noise its
    direction is noise. The filter reports it along the direction last seen beyond r_trust instead."""
    rng = np.random.default_rng(1)
    f = SenseFilter(Sensing(noise=0.002), v_body_max=0.05)
    q = np.zeros((1, 3))
    f(np.array([[0.0, 0.0, 0.02]]), np.array([True]), q)              # 20 mm above: trusted, normal +z
    for _ in range(30):                                               # the query point goes inside
        z = q + 1e-6 * np.array([0.0, 0.0, 1.0]) + rng.normal(0.0, 0.002, 3)
        est, _ = f(z, np.array([True]), q)
        d = est[0] - q[0]
        assert np.allclose(d[:2], 0.0) and d[2] > 0.0                 # along +z, whatever the noise


def test_the_task_passes_its_declared_noise_to_the_policy_and_clean_tasks_stay_default():
    from mjsoft import scenes, tasks

    noisy = tasks.task_from_dict(scenes.draw("noisy", 0))
    assert (noisy.sensing.noise, noisy.sensing.latency, noisy.sensing.dropout) == (0.002, 0.05, 0.0)
    assert noisy.sensing.imperfect
    clean = tasks.task_from_dict(scenes.draw("clutter", 0))
    assert clean.sensing == Sensing() and not clean.sensing.imperfect
    again = tasks.task_from_dict(tomllib.loads(noisy.to_toml()), base_dir=None)       # written and read back
    assert again.sensing == noisy.sensing and again.sensing_noise == noisy.sensing_noise
