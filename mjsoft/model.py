"""MuJoCo model of a soft continuum arm: a pseudo-rigid-body (PRB) rod built with ``mujoco.MjSpec``.

Layout: every segment i of length L0_i is cut into N rigid links of
length ds = L0_i / N. Link k carries *disc* k (k = 1..N), the cross-section at arc length k·ds; disc 0
of segment i is the last disc of the previous segment (or the base). The joints of link k sit between
disc k-1 and disc k: a ball joint (bending and torsion) and an axial slide (extension).

* Ball, not universal joint: a chain of universal joints (two hinges) twists by itself when it bends out
  of the x or y plane (measured: 2° per segment at a 3 rad bend, 14 mm at the tip of sim3 in the
  kinematic plant). A ball joint's spring acts on the rotation vector, whose axial part is the rod's
  torsion strain, so every modal (zero-twist) arc is represented exactly. Its stiffness is isotropic:
  E·I/ds in bending and in torsion (1.5 × the tube's G·J; no load of this model twists the rod).
* The joints sit mid-way between the discs (ds/2 on each side). A slide's extension e lengthens the side of
  its ball it comes first on, so a bent chain turns its chords off the arc by about (β/2)·e/(ds + e) (β the
  joint's bend); the order alternates link by link (:func:`mjsoft.rod.slide_first`), so those turns
  cancel in pairs and the chain has no first-order bias, stretched or not.
* Shear (Timoshenko), where it matters (:attr:`mjsoft.arm.Arm.has_shear`: the stubby proto2, not sim3), in
  the pressure plant: two lateral slides per link before its other joints, stiffness κ G A/ds (Cowper's κ).
* Slide stiffness E·A/ds and ball stiffness E·I/ds of the voided section (:attr:`mjsoft.arm.Arm.sections`:
  the annulus less the chamber holes, as the mass); every joint's damping is its stiffness times
  :func:`damping_time` (the material's loss factor at the first bending mode).

Each chamber is a spatial tendon through sites at radius r on the discs 0..N of its own segment
(chamber 1 at 0° on +x, 2 at 120°, 3 at 240°). A tendon through the disc centres (the *spine*) and a fixed
tendon over the segment's slides (*axial*) carry the wall's reaction in the pressure plant (see
:func:`build_spec`).

Every element is named by :mod:`mjsoft.names` and read by name.

The chamber actuators are the plant's (:mod:`mjsoft.plants`): length servos on the chamber tendons, or
pushes p·A on them with the spine and axial tendons carrying the summed end-cap load (the follower couple
and wall tension of the continuous tube). The kinematic plant compiles the length model. Commands in the
action's units are converted by the plants, never here.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft import names, plants, rod
from mjsoft._mujoco import mujoco
from mjsoft.names import CAMERAS  # noqa: F401 - the cameras every model has (``_cameras``)

BASE_MASS = 0.5            # kg
BASE_KP = 4000.0           # N/m, base slide servos
OBSTACLE_SOLREF = (-1.0e5, -300.0)   # direct stiffness/damping: light links must not sink in
OBSTACLE_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
PSI = np.deg2rad([0.0, 120.0, 240.0])

ARM_RGBA = (0.95, 0.62, 0.25, 1.0)
CHAMBER_RGBA = ((0.85, 0.2, 0.2, 1.0), (0.2, 0.7, 0.3, 1.0), (0.2, 0.35, 0.85, 1.0))
OBSTACLE_RGBA = (0.22, 0.24, 0.28, 1.0)
GOAL_RGBA = (0.9, 0.05, 0.05, 0.8)

# contype/conaffinity: arm links collide with obstacles and floor, never with each other or the base.
_ARM_BITS = (1, 0)
_WORLD_BITS = (0, 1)


def links_or_default(links_per_segment: int | None, plant: str = "length") -> int:
    """The link count to use: the given one, else the plant's default (:attr:`mjsoft.plants.Plant.links`)."""
    if links_per_segment is None:
        return plants.get(plant).links
    n = int(links_per_segment)
    if n < 2:
        raise ValueError(f"links_per_segment must be >= 2, got {links_per_segment}")
    return n


def floor_height(arm) -> float:
    """Floor plane height, m: below the pedestal so that a standing arm never touches it."""
    return -max(0.02, 1.5 * max(s.outer_diameter for s in arm.segments))


def damping_time(arm) -> float:
    """β, s: every joint's damping is β × its stiffness (stiffness-proportional, Rayleigh), so mode k has the
    damping ratio ζ_k = β ω_k / 2. β = η / ω1 gives the first bending mode the material's ζ1 = η/2 (η the loss
    factor ``material.loss_factor``); the higher modes are damped more (numerically welcome, physically an
    overestimate)."""
    return arm.material.loss_factor / arm.first_mode


def _link_inertia(seg, section, density: float, length: float):
    """Mass and diagonal inertia of a piece of the voided tube (``section``: chambers removed), about its centre."""
    m = density * section.area * length
    ro2, ri2 = (seg.outer_diameter / 2) ** 2, (seg.inner_diameter / 2) ** 2
    ixx = m * (3.0 * (ro2 + ri2) + length**2) / 12.0
    izz = m * (ro2 + ri2) / 2.0
    return m, (ixx, ixx, izz)


def build_spec(arm, scene=None, *, links_per_segment: int | None = None, plant: str = "length",
               gravity: bool = True, timestep: float | None = None) -> mujoco.MjSpec:
    """Build the MjSpec of ``arm`` in ``scene``.

    Args:
        arm: :class:`mjsoft.arm.Arm` (fixed or planar base).
        scene: :class:`mjsoft.scene.Scene` or None (floor only).
        links_per_segment: N rigid links per segment (default: the plant's).
        plant: a name of :data:`mjsoft.plants.PLANTS` (selects the chamber actuators).
        gravity: gravity on (−9.81 m/s² along −z) or off.
        timestep: s (default: the plant's).
    Returns:
        An uncompiled ``mujoco.MjSpec``; :func:`build_model` compiles it.
    """
    from mjsoft.scene import Scene

    plant_cls = plants.get(plant)
    n_links = links_or_default(links_per_segment, plant)
    scene = Scene() if scene is None else scene
    dt = plant_cls.timestep if timestep is None else float(timestep)
    total = arm.total_length
    spec = mujoco.MjSpec()
    spec.modelname = f"mjsoft_{arm.name}"
    opt = spec.option
    opt.timestep = dt
    opt.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    opt.solver = mujoco.mjtSolver.mjSOL_CG
    opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    opt.gravity = (0.0, 0.0, -9.81 if gravity else 0.0)
    spec.compiler.autolimits = True
    _visuals(spec, total)

    world = spec.worldbody
    zf = floor_height(arm)
    if scene.floor:
        world.add_geom(name=names.FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, pos=(0, 0, zf),
                       size=(max(1.0, 3 * total), max(1.0, 3 * total), 0.05), material="floor_mat",
                       contype=_WORLD_BITS[0], conaffinity=_WORLD_BITS[1])
    world.add_light(name="key", pos=(0.5 * total, -0.8 * total, 2.5 * total), dir=(-0.2, 0.3, -1.0),
                    type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=(0.7, 0.7, 0.7),
                    specular=(0.2, 0.2, 0.2), castshadow=True)
    world.add_light(name="fill", pos=(-total, total, 2.0 * total), dir=(0.4, -0.4, -1.0),
                    type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=(0.3, 0.3, 0.3),
                    castshadow=False)
    _cameras(world, total)

    # Base: the pedestal never collides (an accidental base contact halves the speed).
    r_out = arm.segments[0].outer_diameter / 2
    if arm.planar:
        parent = world.add_body(name=names.BASE, pos=(0, 0, 0))
        parent.explicitinertial = True
        parent.mass = BASE_MASS
        parent.ipos = (0, 0, zf / 2)
        parent.inertia = (BASE_MASS * 0.01, BASE_MASS * 0.01, BASE_MASS * 0.01)
        for axis_name, axis in zip(names.BASE_JOINTS, ((1, 0, 0), (0, 1, 0))):
            parent.add_joint(name=axis_name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                             damping=[1.0, 0, 0])
    else:
        parent = world
    parent.add_geom(name=names.BASE_GEOM, type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=(0, 0, zf / 2),
                    size=(2.0 * r_out, abs(zf) / 2, 0), material="base_mat", contype=0, conaffinity=0)

    E = arm.material.young_modulus
    beta = damping_time(arm)
    # Shear in the pressure plant only: the length servos' tendon kink forces would shear a stubby rod off the
    # modal shape their chamber lengths set (proto2: 14 % of L p95), and the kinematic plant writes that shape.
    shear_on = arm.has_shear and plant == "pressure"
    disc_z = 0.0        # position of the parent's last disc along its own z axis
    link = 0            # link index over the whole chain
    for i, seg in enumerate(arm.segments, start=1):
        ds = seg.length / n_links
        nxt = arm.segments[i].length / n_links if i < arm.n_segments else 0.0
        sec = arm.sections[i - 1]
        k_bend = E * sec.second_moment / ds
        k_axial = E * sec.area / ds
        k_shear = sec.shear_coefficient * arm.material.shear_modulus * sec.area / ds
        _disc_sites(parent, i, 0, seg.actuator_radius, disc_z)
        for k in range(1, n_links + 1):
            pos = (0, 0, disc_z + ds / 2) if k == 1 else (0, 0, ds)
            body = parent.add_body(name=names.link(i, k), pos=pos)
            # Body k spans its joint to the next joint: ds, or up to the next segment's first joint (the tip
            # link: half a link).
            length = ds / 2 + (ds / 2 if k < n_links else nxt / 2)
            m, inertia = _link_inertia(seg, sec, arm.material.density, length)
            body.explicitinertial = True
            body.mass = m
            body.ipos = (0, 0, length / 2)
            body.inertia = inertia
            slide = dict(name=names.slide(i, k), type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(0, 0, 1),
                         stiffness=[k_axial, 0, 0], damping=[beta * k_axial, 0, 0])
            ball = dict(name=names.bend(i, k), type=mujoco.mjtJoint.mjJNT_BALL,
                        stiffness=[k_bend, 0, 0], damping=[beta * k_bend, 0, 0])
            shear = [dict(name=names.shear(i, k, a), type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                          stiffness=[k_shear, 0, 0], damping=[beta * k_shear, 0, 0])
                     for a, axis in (("x", (1, 0, 0)), ("y", (0, 1, 0)))] if shear_on else []
            # Shear first (the parent section's frame: 0.23 % of L on proto2 hanging at 5 links, 0.32 % after the
            # ball), then the slide and the ball in the alternating order (rod.slide_first).
            joints = [*shear, slide, ball] if rod.slide_first(link) else [*shear, ball, slide]
            for joint in joints:
                body.add_joint(**joint)
            link += 1
            body.add_geom(name=names.link(i, k), type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                          fromto=(0, 0, 0, 0, 0, max(length, 1e-4)), size=(seg.outer_diameter / 2, 0, 0),
                          material="arm_mat", contype=_ARM_BITS[0], conaffinity=_ARM_BITS[1],
                          group=0)
            _disc_sites(body, i, k, seg.actuator_radius, ds / 2)
            parent = body
        disc_z = ds / 2
        for j in names.CHAMBERS:
            t = spec.add_tendon(name=names.chamber(i, j), width=0.15 * seg.chamber_diameter,
                                rgba=CHAMBER_RGBA[j - 1])
            for k in range(n_links + 1):
                t.wrap_site(names.chamber_site(i, k, j))
        t = spec.add_tendon(name=names.spine(i), width=1e-4, rgba=(1, 1, 1, 0))
        for k in range(n_links + 1):
            t.wrap_site(names.disc(i, k))
        t = spec.add_tendon(name=names.axial(i))
        for k in range(1, n_links + 1):
            t.wrap_joint(names.slide(i, k), 1.0)
    parent.add_site(name=names.TIP, pos=(0, 0, disc_z), size=(0.004, 0, 0), rgba=(1, 1, 1, 0.6))

    _base_actuators(spec, arm)
    plant_cls.add_actuators(spec, arm)
    _scene_objects(spec, scene, total)
    return spec


def build_model(arm, scene=None, *, links_per_segment: int | None = None, plant: str = "length",
                gravity: bool = True, timestep: float | None = None) -> mujoco.MjModel:
    """Compile :func:`build_spec` (same arguments) into a ``mujoco.MjModel``."""
    return build_spec(arm, scene, links_per_segment=links_per_segment, plant=plant, gravity=gravity,
                      timestep=timestep).compile()


def _disc_sites(body, i: int, k: int, r: float, z: float) -> None:
    body.add_site(name=names.disc(i, k), pos=(0, 0, z), size=(0.001, 0, 0), rgba=(1, 1, 1, 0), group=4)
    for j, psi in enumerate(PSI, start=1):
        body.add_site(name=names.chamber_site(i, k, j), pos=(r * math.cos(psi), r * math.sin(psi), z),
                      size=(0.0012, 0, 0), rgba=CHAMBER_RGBA[j - 1], group=4)


def _base_actuators(spec, arm) -> None:
    """Position servos on the planar base's slides (the first actuators, before the plant's)."""
    if arm.planar:
        for name in names.BASE_JOINTS:
            a = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                                  ctrlrange=(-arm.base_range, arm.base_range))
            a.set_to_position(kp=BASE_KP, dampratio=1.0)


def _scene_objects(spec, scene, total: float) -> None:
    shapes = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
              "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}
    for k, ob in enumerate(scene.obstacles):
        size = list(ob.size) + [0.0] * (3 - len(ob.size))
        # A moving obstacle's geom sits in a mocap body of the same name (the physics moves it every step).
        body, pos = spec.worldbody, ob.position
        if ob.motion is not None:
            body = spec.worldbody.add_body(name=names.obstacle(k), pos=ob.motion.start(ob.position), mocap=True)
            pos = (0.0, 0.0, 0.0)
        g = body.add_geom(name=names.obstacle(k), type=shapes[ob.shape], pos=pos, size=size, material="obstacle_mat",
                          contype=_WORLD_BITS[0], conaffinity=_WORLD_BITS[1], solref=OBSTACLE_SOLREF,
                          solimp=OBSTACLE_SOLIMP)
        # Task files give radians (MuJoCo's default "xyz" sequence); the spec compiler reads degrees.
        g.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
        g.alt.euler = np.degrees(ob.euler) if spec.compiler.degree else ob.euler
    # Distance probe for mjsoft.sensing: a tiny invisible sphere that never collides; the sensor moves
    # its world pose to each query point and calls mj_geomDistance against every obstacle.
    spec.worldbody.add_geom(name=names.PROBE, type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=(0, 0, -1.0),
                            size=(1e-4, 0, 0), contype=0, conaffinity=0, group=5, rgba=(0, 0, 0, 0))
    if scene.goal is not None:
        pos, rgba = scene.goal, GOAL_RGBA
    else:
        pos, rgba = (0.0, 0.0, total), (1, 0, 0, 0)
    spec.worldbody.add_site(name=names.GOAL, pos=pos, size=(max(scene.goal_tolerance, 0.004), 0, 0),
                            rgba=rgba)


def _cameras(world, total: float) -> None:
    h = 0.55 * total
    d = 2.6 * total
    world.add_camera(name="front", pos=(0, -d, h), xyaxes=(1, 0, 0, 0, 0, 1), fovy=45)
    world.add_camera(name="side", pos=(d, 0, h), xyaxes=(0, 1, 0, 0, 0, 1), fovy=45)
    world.add_camera(name="top", pos=(0, 0, 2.2 * d), xyaxes=(1, 0, 0, 0, 1, 0), fovy=45)
    world.add_camera(name="oblique", pos=(0.7 * d, -0.7 * d, 1.4 * total),
                     xyaxes=(0.7071, 0.7071, 0, -0.35, 0.35, 0.87), fovy=45)


def _visuals(spec, total: float) -> None:
    g = spec.visual.global_
    g.offwidth, g.offheight = 1280, 720
    spec.visual.quality.shadowsize = 2048
    spec.stat.center = (0, 0, 0.5 * total)
    spec.stat.extent = 1.5 * total
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=(0.55, 0.7, 0.9),
                     rgb2=(0.05, 0.08, 0.15), width=256, height=256)
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=(0.82, 0.82, 0.8),
                     rgb2=(0.68, 0.68, 0.66), width=256, height=256)
    floor = spec.add_material(name="floor_mat", texrepeat=(8, 8), reflectance=0.05)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.add_material(name="arm_mat", rgba=ARM_RGBA, specular=0.3, shininess=0.3)
    spec.add_material(name="base_mat", rgba=(0.35, 0.35, 0.38, 1.0))
    spec.add_material(name="obstacle_mat", rgba=OBSTACLE_RGBA, specular=0.2)
