"""Standalone MJCF of an arm (and a task's scene), as MuJoCo users share models (Menagerie style).

:func:`export` writes three files into a folder:

* ``<arm>.xml`` -- the robot alone: options, the rod's bodies, joints, tendons and the plant's chamber
  actuators, with keyframes ``rest`` (straight, servos settled) and, for a task, ``start`` (the task's start
  configuration);
* ``scene.xml`` -- ``<include file="<arm>.xml"/>`` plus floor, lights, cameras and, for a task, its
  obstacles and goal site;
* ``README.md`` -- the arm's parameters and where each comes from, how the MJCF numbers derive from them,
  what ``ctrl`` means, and what stays in mjsoft.

Both files come from :func:`mjsoft.model.build_spec` through ``MjSpec.to_xml``, written with 17 significant
digits (MuJoCo's XML writer rounds to 6 by default) and then shortened to the shortest text that reads back as
the same number, so ``mujoco.MjModel.from_xml_path("scene.xml")`` compiles the very model mjsoft simulates
(without mjsoft's invisible distance probe).

The kinematic plant has no dynamics of its own (it writes the modal shape into the joints): its export is the
model it compiles, the length plant's servos at the kinematic plant's link count and timestep. Stepping that file
in MuJoCo runs the servos.
"""

from __future__ import annotations

import contextlib
import ctypes
import pathlib
import re
import xml.etree.ElementTree as ET

import numpy as np

from mjsoft import model as model_lib
from mjsoft import names, plants, resources
from mjsoft._mujoco import mujoco
from mjsoft.arm import Arm, load_arm
from mjsoft.config import read_toml
from mjsoft.errors import MjsoftError
from mjsoft.physics import SoftArmPhysics
from mjsoft.scene import Scene
from mjsoft.tasks import TaskSpec, load_task

FULL_DIGITS = 17         # significant digits that round-trip any double
SCENE_FILE = "scene.xml"
# Attributes MuJoCo stores as float32: their shortest text is the shortest float32 text.
_FLOAT32 = frozenset({"rgba", "rgb1", "rgb2", "specular", "shininess", "reflectance", "emission", "diffuse",
                      "ambient", "texrepeat"})
# Attributes that hold names: never rewritten, even where a name reads as a number.
_TEXT = frozenset({"name", "model", "file", "class", "childclass", "material", "texture", "body", "joint", "site",
                   "tendon", "target"})
_NUMBER = re.compile(r"[-+]?(\d+\.\d*|\.\d+|\d+)([eE][-+]?\d+)?")


def resolve(what: str | pathlib.Path | Arm | TaskSpec) -> tuple[Arm, TaskSpec | None]:
    """(arm, task or None) of a shipped arm or task name, an arm or task TOML, an Arm or a TaskSpec."""
    if isinstance(what, TaskSpec):
        return what.arm, what
    if isinstance(what, Arm):
        return what, None
    if resources.is_path(what):
        path = pathlib.Path(what)
        if path.is_file() and "arm" in read_toml(path):       # a task names its arm; an arm file has no such key
            task = load_task(path)
            return task.arm, task
        return load_arm(path), None                           # (or its one-line error)
    if resources.resolve(what, resources.models_dir()) is not None:
        return load_arm(what), None
    if resources.resolve(what, resources.tasks_dir()) is not None:
        task = load_task(what)
        return task.arm, task
    raise MjsoftError(f"no such arm or task (arms: {', '.join(resources.available(resources.models_dir()))}; "
                      f"tasks: {', '.join(resources.available(resources.tasks_dir()))}; or a path to a .toml file)",
                      file=str(what))


def export(what, out_dir: str | pathlib.Path, *, plant: str | None = None,
           links_per_segment: int | None = None, gravity: bool = True) -> dict[str, pathlib.Path]:
    """Write ``<arm>.xml``, ``scene.xml`` and ``README.md`` of an arm or task into ``out_dir``.

    Args:
        what: a shipped arm or task name, a path to an arm or task TOML, an :class:`Arm` or a :class:`TaskSpec`.
        out_dir: the folder (created; the three files in it are replaced).
        plant: the plant whose actuators the file carries (default: the task's plant, a kinematic task's
            and a bare arm's ``length``).
        links_per_segment: rigid links per segment (default: the plant's).
        gravity: gravity on or off.
    Returns:
        {"arm": path, "scene": path, "readme": path}.
    """
    arm, task = resolve(what)
    plant = plant or (task.plant if task is not None and plants.get(task.plant).dynamic else "length")
    plant_cls = plants.get(plant)
    n_links = model_lib.links_or_default(links_per_segment, plant)
    scene = task.scene if task is not None else Scene()
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise MjsoftError("is a file, not a folder", file=out, key="out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise MjsoftError(f"cannot create the folder ({err.strerror})", file=out, key="out") from None

    spec = model_lib.build_spec(arm, scene, links_per_segment=n_links, plant=plant, gravity=gravity)
    _add_keys(spec, arm, scene, task, plant_cls, n_links, gravity)
    spec.compile()
    with full_precision():
        xml = spec.to_xml()
    arm_file = f"{arm.name}.xml"
    robot, world = split(xml, arm_file, model=f"{arm.name} scene" if task is None else f"{task.name} ({arm.name})")
    paths = {"arm": out / arm_file, "scene": out / SCENE_FILE, "readme": out / "README.md"}
    note = f"mjsoft export of {arm.name}, {plant} plant, {n_links} links per segment; see README.md"
    paths["arm"].write_text(_text(robot, note))
    paths["scene"].write_text(_text(world, note))
    paths["readme"].write_text(readme(arm, task, plant, n_links, spec, gravity))
    return paths


def _add_keys(spec, arm, scene, task, plant_cls, n_links, gravity) -> None:
    """Keyframes ``rest`` (and ``start`` for a task): the modal shape of the command, the chamber actuators'
    ctrl for it and their lag states settled on it (what mjsoft's physics starts from)."""
    # The kinematic plant's servos are idle in mjsoft; a plain MuJoCo user gets the length plant's ctrl.
    servo = "pressure" if plant_cls.name == "pressure" else "length"
    physics = SoftArmPhysics.build(arm, scene, plant=servo, links_per_segment=n_links, gravity=gravity,
                                   pressure_map=arm.actuation.pressure_map)
    commands = {"rest": np.zeros(arm.n_action)}
    if task is not None:
        commands["start"] = np.concatenate([task.start_base if arm.planar else [], task.start_q])
    for name, q in commands.items():
        physics.reset_to(q)
        d = physics.data.ptr
        spec.add_key(name=name, qpos=d.qpos.copy(), ctrl=d.ctrl.copy(), act=d.act.copy())


@contextlib.contextmanager
def full_precision(digits: int = FULL_DIGITS):
    """MuJoCo's XML writer at ``digits`` significant digits within the block (its default is 6).

    The writer's precision is a thread-local setting that libmujoco exports but the Python bindings do not
    wrap; without it the export refuses to run rather than write rounded numbers."""
    lib = ctypes.CDLL(str(_libmujoco()))
    try:
        get, put = lib._mjPRIVATE__get_xml_precision, lib._mjPRIVATE__set_xml_precision
    except AttributeError:
        raise MjsoftError(f"MuJoCo {mujoco.__version__} offers no way to write full-precision XML") from None
    get.restype, put.argtypes, put.restype = ctypes.c_int, [ctypes.c_int], None
    before = get()
    put(digits)
    try:
        yield
    finally:
        put(before)


def _libmujoco() -> pathlib.Path:
    folder = pathlib.Path(mujoco.__file__).parent
    found = sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib")) + \
        sorted(folder.glob("mujoco*.dll"))
    if not found:
        raise MjsoftError(f"the MuJoCo library is not in {folder}")
    return found[0]


def split(xml: str, arm_file: str, model: str) -> tuple[ET.Element, ET.Element]:
    """Split one model's MJCF into the robot (``<mujoco>`` of the arm) and the scene that includes it.

    The scene takes statistic, visual, textures, the materials only its elements use, and the world's floor,
    obstacles (a moving one: its mocap body, at its start), goal site, cameras and lights; the distance probe
    (mjsoft's sensor) is dropped; everything else (options, the base and the rod, tendons, actuators,
    keyframes) is the robot's."""
    robot = ET.fromstring(xml)
    world = ET.Element("mujoco", model=model)
    ET.SubElement(world, "include", file=arm_file)
    for tag in ("statistic", "visual"):
        for el in robot.findall(tag):
            robot.remove(el)
            world.append(el)
    scene_body = ET.Element("worldbody")
    for wb in robot.findall("worldbody"):
        for el in list(wb):
            name = el.get("name")
            if el.tag == "geom" and name == names.PROBE:
                wb.remove(el)
            elif el.tag in ("camera", "light") or (el.tag == "geom" and name != names.BASE_GEOM) or \
                    (el.tag == "site" and name == names.GOAL) or el.get("mocap") == "true":   # moving obstacles
                wb.remove(el)
                scene_body.append(el)
    used = {el.get("material") for el in robot.iter() if el.get("material")}
    scene_assets = ET.Element("asset")
    for asset in robot.findall("asset"):
        for el in list(asset):
            if el.tag == "texture" or (el.tag == "material" and el.get("name") not in used):
                asset.remove(el)
                scene_assets.append(el)
    for part in (scene_assets, scene_body):
        if len(part):
            world.append(part)
    for root in (robot, world):
        for el in root.iter():
            for key, value in el.attrib.items():
                if key not in _TEXT:
                    el.set(key, shortest(value, float32=key in _FLOAT32))
    return robot, world


def shortest(value: str, *, float32: bool = False) -> str:
    """Each number of an attribute value as the shortest text that reads back as the same double
    (float32 for MuJoCo's float attributes); integers and names unchanged."""
    def one(tok: str) -> str:
        if not _NUMBER.fullmatch(tok) or not re.search(r"[.eE]", tok):
            return tok
        x = float(tok)
        text = str(np.float32(x)) if float32 and float(np.float32(x)) == x else repr(x)
        return text[:-2] if text.endswith(".0") else text
    return " ".join(one(t) for t in value.split(" ")) if value.strip() else value


def _text(root: ET.Element, note: str) -> str:
    ET.indent(root, "  ")
    return f"<!-- {note} -->\n" + ET.tostring(root, encoding="unicode") + "\n"


def readme(arm: Arm, task: TaskSpec | None, plant: str, n_links: int, spec, gravity: bool = True) -> str:
    """The README of an export: what the files are, the arm's parameters and their sources, how the MJCF
    numbers derive from them, the meaning of ``ctrl``, and what only mjsoft does."""
    src = pathlib.Path(arm.source).name if arm.source else "an Arm built in Python"
    what = f"task `{task.name}` ({task.source})" if task is not None else f"arm `{arm.name}`"
    lines = [f"# {arm.name}: standalone MJCF", "",
             f"Exported by `mjsoft export` from {what}: the {plant} plant's actuators, {n_links} rigid links per "
             f"segment, timestep {spec.option.timestep:g} s (`discrete` integrator), gravity "
             f"{'on' if gravity else 'off'}.", "",
             f"- `{arm.name}.xml`: the arm alone (base, rod, chamber tendons, actuators; "
             + ("keyframes `rest` and `start`, the task's start)." if task is not None else "keyframe `rest`)."),
             "- `scene.xml`: includes it and adds the floor, lights, cameras"
             + (f", the task's {len(task.obstacles)} obstacle(s) and its goal site." if task is not None else "."),
             "", "    python -m mujoco.viewer --mjcf scene.xml        # then load the keyframe `rest`", "",
             "```python", "import mujoco", "m = mujoco.MjModel.from_xml_path(\"scene.xml\")",
             "d = mujoco.MjData(m)", "mujoco.mj_resetDataKeyframe(m, d, m.key(\"rest\").id)",
             f"mujoco.mj_step(m, d, {round(1 / spec.option.timestep)})      # 1 s", "```", "", "## Controls", ""]
    lines += _controls(arm, plant)
    lines += ["", "## Parameters", "", f"From `{src}` (SI units):", "", "| parameter | value |", "|---|---|"]
    seg = arm.segments
    per = lambda f: ", ".join(f"{f(s):g}" for s in seg)  # noqa: E731
    rows = [("segments", arm.n_segments), ("base", f"{arm.base} (travel ±{arm.base_range:g} m)"),
            ("L0 per segment, m", per(lambda s: s.length)), ("r, m", per(lambda s: s.actuator_radius)),
            ("l_min / l_max, m", ", ".join(f"{s.l_min:g} / {s.l_max:g}" for s in seg)),
            ("outer / inner / chamber diameter, m",
             ", ".join(f"{s.outer_diameter:g} / {s.inner_diameter:g} / {s.chamber_diameter:g}" for s in seg)),
            ("E, Pa", f"{arm.material.young_modulus:g}"), ("density, kg/m³", f"{arm.material.density:g}"),
            ("chambers per actuator", arm.actuation.chambers_per_actuator),
            ("pressure_max, Pa", f"{arm.pressure_max:g}")]
    lines += [f"| {k} | {v} |" for k, v in rows]
    sources = _sources(arm.name)
    lines += ["", "Where they come from (models/README.md of mjsoft):", "", *sources] if sources else \
        ["", "No sources are recorded for this arm (not a shipped arm): see its TOML file."]
    lines += ["", "## How the MJCF numbers derive from them", "",
              "Each segment is N rigid links of length ds = L0/N (a pseudo-rigid-body rod). Per link:",
              "",
              "- ball joint (bending, torsion): stiffness E·I/ds, I of the tube less its chamber holes;",
              "- axial slide (extension): stiffness E·A/ds, A = π/4 (D² − d²) − 3 × chambers per actuator × π/4 d_c²;",
              f"- joint damping {model_lib.damping_time(arm):.3g} s × the joint's stiffness (loss factor "
              f"{arm.material.loss_factor:g});",
              "- mass: density × A × link length, inertia of that hollow tube;",
              "- chamber j of a segment: a spatial tendon through sites at radius r, angle 0°, 120°, 240° on "
              "the segment's discs; the spine tendon runs through the disc centres, the axial tendon over the "
              "slides;",
              f"- every chamber actuator follows its ctrl with a first-order lag of {plants.CHAMBER_TAU:g} s "
              "(`filterexact`, the chamber's filling time);",
              "- the floor sits below the pedestal; the links collide with the floor and the obstacles, never "
              "with each other.", "", "## What stays in mjsoft", ""]
    lines += _not_in_file(plant)
    return "\n".join(lines) + "\n"


def _controls(arm: Arm, plant: str) -> list[str]:
    out = []
    if arm.planar:
        out.append(f"- `{names.BASE_JOINTS[0]}`, `{names.BASE_JOINTS[1]}`: base position servos, m, "
                   f"±{arm.base_range:g}.")
    if plant == "pressure":
        out += ["- `segI_chJ`: channel pressure p, Pa, in [0, pressure_max]; the tendon is pushed with p·A "
                "(A = chambers per actuator × chamber area).",
                "- `segI_spine`, `segI_axial`: the sum of segment I's three pressures, Pa: the wall's reaction "
                "to the chambers' end-cap load. Set them with the chambers, or the rod is not in balance."]
    else:
        out += ["- `segI_chJ`: chamber J of segment I, target length of its tendon, m: a position servo with "
                f"gain {plants.KP_RATIO:g} × the chamber line's stiffness. The tendon of a chamber of length "
                "L0 + l bent by φ measures (L0 + l)·sinc(φ/2N), N links."]
        if plant == "kinematic":
            out.append("- The kinematic plant itself has no dynamics: mjsoft writes the modal shape of the "
                       "command into the joints each step. This file carries the model that plant compiles "
                       "(the length plant's servos, at its link count and timestep); MuJoCo steps the servos.")
        out.append("- The keyframes hold the matching ctrl: with ctrl left at 0 the length servos pull every "
                   "chamber to its lower limit.")
    return out


def _not_in_file(plant: str) -> list[str]:
    out = ["- The command pipeline: mjsoft's actions are chamber length changes l (m); it converts them to this "
           "file's ctrl (tendon lengths, or pressures through the pressure map) and clips them to range.",
           "- The navigation policies, the sensing (closest points to the obstacles) and the health monitor."]
    if plant == "pressure":
        out.append("- The pseudo-rigid-body correction: every 5 steps mjsoft sets the joints' spring references "
                   "from the current state (`rod.prb_rest_shape`), so the rod's statics are the continuous "
                   "tube's. A plain MuJoCo run of this file steps the uncorrected rod: the same model, but its "
                   "bent shapes differ from mjsoft's pressure plant.")
    return out


def _sources(arm_name: str) -> list[str]:
    """The section of models/README.md on a shipped arm (its parameter table with sources), or []."""
    path = resources.models_dir() / "README.md"
    if not path.is_file():
        return []
    text = path.read_text().splitlines()
    start = next((i for i, line in enumerate(text) if line.startswith(f"## {arm_name} ")), None)
    if start is None:
        return []
    end = next((i for i in range(start + 1, len(text)) if text[i].startswith("## ")), len(text))
    return "\n".join(text[start + 1:end]).strip().splitlines()
