"""The fast read-outs (bounding-box pruning, site polylines, vectorised backbone points) against the
brute-force MuJoCo answers they replace."""

import mujoco
import numpy as np
import pytest

from mjsoft import names
from mjsoft.arm import load_arm
from mjsoft.physics import SoftArmPhysics
from mjsoft.scene import Obstacle, Scene
from mjsoft.sensing import BoxBounds, ClosestPointSensor

SHAPES = (Obstacle("box", (0.10, 0.02, 0.30), (0.05, 0.04, 0.003), (0.3, -0.5, 0.2)),
          Obstacle("sphere", (-0.06, 0.05, 0.25), (0.03,)),
          Obstacle("capsule", (0.0, -0.08, 0.35), (0.015, 0.05), (1.2, 0.0, 0.4)),
          Obstacle("cylinder", (0.05, 0.07, 0.42), (0.02, 0.03), (0.0, 0.9, -0.3)))


@pytest.fixture(scope="module")
def bent_physics():
    """sim3 bent into the obstacles of every shape (length plant, so the state is a real rod)."""
    arm = load_arm("sim3")
    ph = SoftArmPhysics.build(arm, Scene(obstacles=SHAPES), plant="length")
    q = np.random.default_rng(3).uniform(arm.q_min, arm.q_max)
    ph.reset_to(q)
    ph.step(20)
    return ph


def _brute_sense(m, d, sensor, points):
    """The unpruned loop: every point against every obstacle."""
    reach = sensor.cutoff + sensor.margin + sensor.probe_radius
    xpos = d.geom_xpos[sensor.probe]
    saved = xpos.copy()
    fromto = np.zeros(6)
    best = np.full(len(points), np.inf)
    for k, p in enumerate(points):
        xpos[:] = p
        for g in sensor.obstacles:
            r = mujoco.mj_geomDistance(m, d, sensor.probe, g, reach, fromto)
            if r < reach:
                best[k] = min(best[k], r + sensor.probe_radius - sensor.margin)
    xpos[:] = saved
    return best


def test_box_bounds_are_a_lower_bound_and_exact_for_a_box(bent_physics):
    ph = bent_physics
    m, d = ph.model.ptr, ph.data.ptr
    mujoco.mj_kinematics(m, d)
    probe = m.geom("probe").id
    pts = np.random.default_rng(0).uniform([-0.2, -0.2, 0.1], [0.2, 0.2, 0.55], size=(300, 3))
    lower = BoxBounds(m, ph.obstacle_geom_ids())(d, pts)
    fromto = np.zeros(6)
    r_probe = m.geom_size[probe, 0]
    xpos = d.geom_xpos[probe]
    saved = xpos.copy()
    for k, p in enumerate(pts):
        xpos[:] = p
        for j, g in enumerate(ph.obstacle_geom_ids()):
            true = mujoco.mj_geomDistance(m, d, probe, int(g), 10.0, fromto) + r_probe
            if true > 0:
                assert lower[k, j] <= true + 1e-9
                if j == 0:                                   # the box: its bounding box is itself
                    assert lower[k, j] == pytest.approx(true, abs=1e-7)
            else:
                assert lower[k, j] == 0.0
    xpos[:] = saved


def test_box_bounds_read_consecutive_ids_through_a_slice_and_others_through_a_gather(bent_physics):
    """Consecutive geom ids (the obstacles) are read as a view, any other order by index: same bounds."""
    ph = bent_physics
    m, d = ph.model.ptr, ph.data.ptr
    mujoco.mj_kinematics(m, d)
    ids = ph.obstacle_geom_ids()
    fast, gathered = BoxBounds(m, ids), BoxBounds(m, ids[::-1])
    assert isinstance(fast._rows, slice) and not isinstance(gathered._rows, slice)
    pts = np.random.default_rng(2).uniform([-0.2, -0.2, 0.1], [0.2, 0.2, 0.55], size=(50, 3))
    np.testing.assert_array_equal(fast(d, pts), gathered(d, pts)[:, ::-1])


@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_pruned_sensing_equals_the_brute_force_loop(bent_physics, margin):
    ph = bent_physics
    m, d = ph.model.ptr, ph.data.ptr
    mujoco.mj_kinematics(m, d)
    sensor = ClosestPointSensor(m, ph.obstacle_geom_ids(), cutoff=0.06, margin=margin)
    pts = np.random.default_rng(1).uniform([-0.15, -0.15, 0.15], [0.15, 0.15, 0.5], size=(400, 3))
    closest, valid, dist = sensor.sense(d, pts)
    ref = _brute_sense(m, d, sensor, pts)
    in_range = ref < sensor.cutoff
    assert 20 < in_range.sum() < 380                      # the sample mixes near and far points
    np.testing.assert_array_equal(valid > 0.5, in_range)
    np.testing.assert_allclose(dist[in_range], ref[in_range], atol=1e-12)
    assert np.all(np.isinf(dist[~in_range])) and np.all(closest[~in_range] == 0.0)


def test_pruned_min_clearance_equals_every_pair(bent_physics):
    ph = bent_physics
    m, d = ph.model.ptr, ph.data.ptr
    fromto = np.zeros(6)
    for seed in range(5):
        arm = ph.arm
        ph.reset_to(np.random.default_rng(seed).uniform(arm.q_min, arm.q_max))
        got = ph.min_clearance()
        ref = min(mujoco.mj_geomDistance(m, d, int(g), int(o), 1.0, fromto)
                  for g in ph.link_geom_ids() for o in ph.obstacle_geom_ids())
        assert got == ref


@pytest.mark.parametrize("plant", ["kinematic", "length", "pressure"])
def test_tendon_polylines_are_mujoco_tendon_lengths(plant):
    arm = load_arm("sim3")
    ph = SoftArmPhysics.build(arm, Scene(), plant=plant)
    ph.reset_to(np.random.default_rng(2).uniform(arm.q_min, arm.q_max))
    ph.step(3)
    got = ph.chamber_tendon_lengths()
    mujoco.mj_forward(ph.model.ptr, ph.data.ptr)
    ids = [ph.model.name2id(names.chamber(i, j), "tendon") for i in range(1, 4) for j in names.CHAMBERS]
    np.testing.assert_allclose(got, ph.data.ten_length[ids], rtol=0, atol=1e-12)


def test_vectorised_backbone_points_are_the_hermite_curve(bent_physics):
    """Each point on the cubic Hermite curve of its two discs (centres and z axes, chord-scaled)."""
    ph = bent_physics
    d, n = ph.data, ph.links_per_segment
    pts = [(1, 0.0), (1, 0.37), (2, 0.5), (3, 0.99), (3, 1.0), (2.0, 0.2)]
    got = ph.body_points(pts)
    for row, (section, xi) in enumerate(pts):
        x = xi * n
        k = min(int(x), n - 1)
        t = x - k
        a = ph.model.name2id(names.disc(int(section), k), "site")
        b = ph.model.name2id(names.disc(int(section), k + 1), "site")
        p0, p1 = d.site_xpos[a], d.site_xpos[b]
        t0, t1 = d.site_xmat[a].reshape(3, 3)[:, 2], d.site_xmat[b].reshape(3, 3)[:, 2]
        c = np.linalg.norm(p1 - p0)
        ref = ((2 * t**3 - 3 * t**2 + 1) * p0 + (t**3 - 2 * t**2 + t) * c * t0
               + (-2 * t**3 + 3 * t**2) * p1 + (t**3 - t**2) * c * t1)
        np.testing.assert_allclose(got[row], ref, atol=1e-12)
    with pytest.raises(ValueError, match="section in 1..3"):
        ph.body_points([(0, 0.5)])


def test_inside_the_margin_the_obstacle_direction_does_not_flip():
    """A backbone point closer to a plate than the margin sees the plate (a hair away) on the plate's
    side, and one inside the plate sees it toward its interior: repulsion always pushes out."""
    scene = Scene(obstacles=(Obstacle("box", (0.1, 0.0, 0.3), (0.05, 0.05, 0.002)),))
    ph = SoftArmPhysics.build(load_arm("sim3"), scene, plant="kinematic")
    mujoco.mj_kinematics(ph.model.ptr, ph.data.ptr)
    sensor = ClosestPointSensor(ph.model.ptr, ph.obstacle_geom_ids(), cutoff=0.06, margin=0.01)
    pts = np.array([[0.1, 0.0, 0.302 + 0.02],     # outside the inflated plate: as before
                    [0.1, 0.0, 0.302 + 0.004],    # inside the margin, above the plate
                    [0.1, 0.0, 0.3015]])          # inside the plate, near its top face
    closest, valid, dist = sensor.sense(ph.data.ptr, pts)
    assert valid.tolist() == [1.0, 1.0, 1.0]
    np.testing.assert_allclose(closest[0], [0.1, 0.0, 0.302 + 0.01], atol=1e-6)
    r_o = closest - pts
    assert r_o[1, 2] < 0 and np.linalg.norm(r_o[1]) <= 1e-5      # toward the plate, at ~0 distance
    assert r_o[2, 2] < 0 and np.linalg.norm(r_o[2]) <= 1e-5      # toward the interior (below the top face)
    np.testing.assert_allclose(dist[1:], [0.004 - 0.01, -0.0005 - 0.01], atol=1e-6)


def test_noise_is_on_the_measured_surface_so_a_point_inside_the_margin_keeps_its_direction(bent_physics):
    """A noisy sensor measures the surface and the margin is added to what it measured: a query point
    inside the inflated sphere (the obstacle reported a hair away) keeps the true direction to within the
    noise over its true distance, where noise added after the inflation would leave a random direction."""
    from mjsoft.motion import SensingDelay, SensingNoise

    ph = bent_physics
    m, d = ph.model.ptr, ph.data.ptr
    mujoco.mj_kinematics(m, d)
    margin, noise = 0.0195, 0.002
    sensor = ClosestPointSensor(m, ph.obstacle_geom_ids(), cutoff=0.06, margin=margin)
    centre, radius = np.array(SHAPES[1].position), SHAPES[1].size[0]
    out = np.array([0.6, 0.8, 0.0])                         # the sphere's outward normal at the query points
    inside = centre + (radius + 0.01) * out                  # 10 mm from the surface, 9.5 mm inside the margin
    outside = centre + (radius + margin + 0.03) * out        # 30 mm beyond the inflated surface
    delay, rng = SensingDelay(SensingNoise(noise=noise), 0.01), np.random.default_rng(0)
    clean, _, _ = sensor.sense(d, np.array([outside]))
    dirs, errs = [], []
    for _ in range(300):
        pts, ok, dist = sensor.sense(d, np.array([inside, outside]), lambda p, v: delay.measure(p, v, rng))
        assert ok.all() and dist[0] < 0.0 < dist[1]
        dirs.append((pts[0] - inside) / np.linalg.norm(pts[0] - inside))
        errs.append(pts[1] - clean[0])
    cos = np.array(dirs) @ -out
    assert cos.min() > np.cos(np.radians(45)) and np.median(cos) > np.cos(np.radians(15))
    errs = np.array(errs)                                    # outside: the measured point's noise, as before
    assert np.abs(errs.mean(axis=0)).max() < 3e-4 and 0.7 * noise < errs.std() < 1.3 * noise
