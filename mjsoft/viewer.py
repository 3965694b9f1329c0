"""The interactive viewer: a policy running live in MuJoCo's passive viewer, or a record replayed.

    mjsoft view plane --controller apf --seed 3     # view_task
    mjsoft view renders/<record>                    # view_record

Both open ``mujoco.viewer.launch_passive`` on the scene and draw, in its user scene, the goal (green)
and each sensed closest obstacle point (magenta sphere, with a line to the arm point it was sensed
from: the tip or an active point), so what the policy sees is shown beside what the arm does. The
loop runs at real time (``speed`` scales it). A window needs a display: GLFW through ``DISPLAY`` or
``WAYLAND_DISPLAY`` (``MUJOCO_GL=glfw``). When the episode or the record ends the window stays on
the last state until it is closed, unless ``duration`` or ``max_steps`` ends the run first.
"""

from __future__ import annotations

import os
import pathlib
import threading
import time

from mjsoft.gl import choose_backend  # noqa: I001 - must precede the first mujoco import

choose_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjsoft.errors import MjsoftError  # noqa: E402
from mjsoft.render import GOAL_RGBA, SENSED_RGBA  # noqa: E402 - the videos' colours, so both read alike

MARKER_RADIUS = 0.006   # m: the sensed-point spheres (the goal sphere is 1.5x)
LINE_PX = 3.0


def _add(scene: mujoco.MjvScene, gtype, size, pos, rgba) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    scene.ngeom += 1    # first: dm_control's scene lists only the geoms in use
    g = scene.geoms[scene.ngeom - 1]
    mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float), np.eye(3).ravel(),
                        np.asarray(rgba, np.float32))
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    return g


def add_markers(scene: mujoco.MjvScene, goal, sensed_points, sensed_valid, sensed_from=None) -> None:
    """Append the goal and the valid sensed points to ``scene`` (the viewer's ``user_scn`` or a render's scene).

    Args:
        goal: (3,), m. sensed_points: (1+M, 3) closest obstacle points, tip first, m.
        sensed_valid: (1+M,), nonzero where that point is within range.
        sensed_from: (1+M, 3) the arm points they were sensed from (tip, active points), or None.
    """
    sphere = mujoco.mjtGeom.mjGEOM_SPHERE
    if np.all(np.isfinite(goal)):
        _add(scene, sphere, [1.5 * MARKER_RADIUS, 0, 0], goal, GOAL_RGBA)
    points = np.asarray(sensed_points, float)
    for j in np.flatnonzero(np.asarray(sensed_valid) > 0.5):
        p = points[j]
        if not np.all(np.isfinite(p)):
            continue
        _add(scene, sphere, [MARKER_RADIUS, 0, 0], p, SENSED_RGBA)
        if sensed_from is None or not np.all(np.isfinite(sensed_from[j])):
            continue
        g = _add(scene, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), SENSED_RGBA)
        if g is not None:
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, LINE_PX, np.asarray(sensed_from[j], float), p)


def _require_display() -> None:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise MjsoftError("no display for a viewer window (DISPLAY and WAYLAND_DISPLAY are unset); "
                          "use `mjsoft run --video` or `mjsoft render` to make a video instead", key="view")


class _Window:
    """The passive viewer as a context: paced syncs, markers, and a clean close (its UI thread joined)."""

    def __init__(self, model, data, speed: float):
        import mujoco.viewer

        if not speed > 0:
            raise MjsoftError(f"must be > 0, got {speed!r}", key="speed")
        self.data, self.speed = data, float(speed)
        before = set(threading.enumerate())
        try:
            self.handle = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        except Exception as err:  # noqa: BLE001 - GLFW failures come as many types
            raise MjsoftError(f"cannot open the viewer window ({str(err).splitlines()[0][:120]})",
                              key="view") from None
        # Interpreter exit while the UI thread still runs crashes it: close() waits for that thread.
        self._threads = [t for t in threading.enumerate() if t not in before]
        self._t0_wall = time.perf_counter()
        self._t0_sim = data.time

    def __enter__(self) -> _Window:
        return self

    def __exit__(self, *exc) -> None:
        self.handle.close()
        for t in self._threads:
            t.join(timeout=10)

    @property
    def open(self) -> bool:
        return self.handle.is_running()

    def show(self, markers: tuple | None) -> None:
        """Draw ``markers`` (the arguments of :func:`add_markers` after the scene), sync, wait for real time."""
        with self.handle.lock():
            self.handle.user_scn.ngeom = 0
            if markers is not None:
                add_markers(self.handle.user_scn, *markers)
        self.handle.sync()
        ahead = (self.data.time - self._t0_sim) / self.speed - (time.perf_counter() - self._t0_wall)
        if ahead > 0:
            time.sleep(ahead)

    def hold(self, limit_s: float | None) -> None:
        """Keep the window on the last state until it is closed (or ``limit_s`` wall seconds pass)."""
        end = None if limit_s is None else time.perf_counter() + limit_s
        while self.open and (end is None or time.perf_counter() < end):
            self.handle.sync()
            time.sleep(0.05)


def _observed_markers(obs) -> tuple:
    return (obs["goal"], obs["sensed_points"], obs["sensed_valid"],
            np.vstack([obs["tip_position"][None], obs["body_points"]]))


def _step_limit(duration: float | None, max_steps: int | None, dt: float) -> int | None:
    if duration is not None and not duration >= 0:
        raise MjsoftError(f"must be >= 0 s, got {duration!r}", key="duration")
    if max_steps is not None and not (isinstance(max_steps, int) and max_steps >= 0):
        raise MjsoftError(f"must be an integer >= 0, got {max_steps!r}", key="max_steps")
    limits = [n for n in (max_steps, None if duration is None else int(round(duration / dt))) if n is not None]
    return min(limits) if limits else None


def view_task(task, controller: str = "mfi", plant: str | None = None, seed: int = 0, *,
              duration: float | None = None, max_steps: int | None = None, speed: float = 1.0) -> dict:
    """Run ``controller`` on ``task`` live in the passive viewer, with the sensed points drawn.

    Args:
        task: a shipped task name, a task TOML path or a :class:`mjsoft.tasks.TaskSpec`.
        controller: ``mfi`` | ``apf``. plant: override the task's plant. seed: the episode's seed
            (the scene ``mjsoft run --seed`` draws).
        duration: stop after this much simulated time, s (None: at the episode's end, then hold
            the window until it is closed). max_steps: stop after this many control steps.
        speed: simulated seconds per wall-clock second.
    Returns:
        {"steps", "sim_time_s", "goal_distance_m", "reached_time_s", "status"} when the run stops.
    """
    from mjsoft import episode, suite, tasks
    from mjsoft.episode import MAX_SEED

    _require_display()
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise MjsoftError(f"must be an integer in 0 .. 2**31 - 1, got {seed!r}", key="seed")
    task = tasks.load_task(task).with_plant(plant)
    limit = _step_limit(duration, max_steps, task.control_dt)
    policy = episode.make_policy(controller, task)
    env = suite.make_environment(task, random=seed)
    ts = env.reset()
    policy.reset()
    physics, steps = env.physics, 0
    with _Window(physics.model.ptr, physics.data.ptr, speed) as window:
        window.show(_observed_markers(ts.observation))
        while window.open and not ts.last() and (limit is None or steps < limit):
            action = policy(ts)
            with window.handle.lock():
                ts = env.step(action)
            steps += 1
            window.show(_observed_markers(ts.observation))
        if limit is None:
            window.hold(None)
    return {"steps": steps, "sim_time_s": float(physics.data.time),
            "goal_distance_m": env.task.goal_distance(physics), "reached_time_s": env.task.reached_time,
            "status": physics.status}


def _record_model(rec) -> mujoco.MjModel:
    """The record's compiled model (``model.xml`` where the record keeps one, else rebuilt from its task)."""
    xml = pathlib.Path(rec.path) / "model.xml"
    if xml.is_file():
        return mujoco.MjModel.from_xml_path(str(xml))
    from mjsoft.render import record_model

    return record_model(rec)


def view_record(path, *, duration: float | None = None, max_steps: int | None = None, speed: float = 1.0) -> dict:
    """Replay a run record in the passive viewer: its logged ``qpos`` at the logged times, sensed points drawn.

    Args:
        path: the record folder. duration, max_steps: stop after this much logged time (s) or
            these many rows (None: play it all, then hold the window until it is closed).
        speed: logged seconds per wall-clock second.
    Returns:
        {"rows": log rows shown, "sim_time_s": the last shown row's time, "status": the record's status}.
    """
    from mjsoft.record import load_record

    _require_display()
    rec = load_record(path)
    log = rec.log
    if rec.n_steps == 0:
        raise MjsoftError("the record has no steps to replay", file=str(rec.path / "log.npz"))
    model = _record_model(rec)
    if log["qpos"].shape[1] != model.nq:
        raise MjsoftError(f"log qpos has {log['qpos'].shape[1]} entries, the task's model has nq = {model.nq}",
                          file=str(rec.path / "log.npz"), key="qpos")
    dt = float(np.median(np.diff(log["time"]))) if rec.n_steps > 1 else 1.0
    limit = _step_limit(duration, max_steps, dt)
    n = rec.n_steps if limit is None else min(rec.n_steps, limit + 1)
    bad = np.flatnonzero(~np.isfinite(log["qpos"]).all(axis=1))
    if bad.size and bad[0] == 0:
        raise MjsoftError("qpos has non-finite values from the first row: nothing to show",
                          file=str(rec.path / "log.npz"), key="qpos")
    n = min(n, int(bad[0])) if bad.size else n   # a diverged run: replayed up to its last finite state
    data = mujoco.MjData(model)
    data.time = float(log["time"][0])   # the window paces the replay from here
    origins = log.get("sensed_from")
    shown = 0
    with _Window(model, data, speed) as window:
        for i in range(n):
            if not window.open:
                break
            with window.handle.lock():
                data.qpos[:] = log["qpos"][i]
                data.mocap_pos[:] = log["mocap_pos"][i] if "mocap_pos" in log else data.mocap_pos   # moving obstacles
                data.time = float(log["time"][i])
                mujoco.mj_forward(model, data)
            window.show((log["goal"], log["sensed_points"][i], log["sensed_valid"][i],
                         None if origins is None else origins[i]))
            shown = i + 1
        if limit is None:
            window.hold(None)
    return {"rows": shown, "sim_time_s": float(log["time"][shown - 1]) if shown else 0.0,
            "status": rec.metrics.get("status")}
