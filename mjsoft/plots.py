"""Comparison plots like the paper's Figs. 4 and 6: (a) the tip trajectory in 3-D and (b) the tip's
position error against time, MFI in blue and APF in red, goal and obstacles marked; and the validation
plot (rod against the modal kinematics).

The functions return ``matplotlib.figure.Figure`` objects and never touch the global backend or pyplot
(a notebook's inline plots keep working); :func:`save` writes one through the Agg canvas, no display
needed. Inputs are run records or their log arrays.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from mjsoft.scene import rotation

COLOURS = {"MFI": "tab:blue", "APF": "tab:red"}
GOAL_COLOUR = "tab:green"   # as in the videos (mjsoft.render)
OTHER_COLOURS = ("tab:purple", "tab:orange", "tab:brown")
OBSTACLE_COLOUR = "0.35"


def _log_and_scene(value):
    """(log arrays, scene or None) of a record path, a Record, or a dict of log arrays."""
    from mjsoft.record import Record, load_record

    if isinstance(value, (str, os.PathLike)):
        value = load_record(value)
    if isinstance(value, Record):
        return value.log, _scene_of(value)
    if isinstance(value, Mapping):
        return value, None
    raise TypeError(f"expected a record path, Record or dict of log arrays, got {type(value).__name__}")


def _scene_of(record):
    """The record's Scene from its task.toml, or None where the task cannot be loaded."""
    try:
        from mjsoft.tasks import load_task
        return load_task(record.task_file).scene
    except Exception:  # noqa: BLE001 - obstacles are decoration here; a plot without them still helps
        return None


def _draw_obstacle(ax, ob, lo, hi) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    pos, size, rot = np.asarray(ob.position, float), np.asarray(ob.size, float), rotation(ob.euler)
    if ob.shape == "box":
        if not np.any(ob.euler):  # axis-aligned: clip to the view, so a wide wall does not swamp the plot
            bmin, bmax = np.maximum(pos - size, lo), np.minimum(pos + size, hi)
            if np.any(bmin > bmax):
                return
            pos, size = (bmin + bmax) / 2, (bmax - bmin) / 2
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners = pos + (signs * size) @ rot.T
        faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
        ax.add_collection3d(Poly3DCollection([corners[f] for f in faces], facecolor=OBSTACLE_COLOUR,
                                             edgecolor="0.2", linewidth=0.3, alpha=0.35))
        return
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, 1, 12))
    r = size[0]
    if ob.shape == "sphere":
        local = np.stack([r * np.cos(u) * np.sin(np.pi * v), r * np.sin(u) * np.sin(np.pi * v),
                          r * np.cos(np.pi * v)], axis=-1)
    else:  # cylinder or capsule along the local z axis, half-length size[1]
        half = size[1]
        z = (2 * v - 1) * half
        rad = np.full_like(v, r)
        if ob.shape == "capsule":  # hemispherical caps: stretch the parameter range past the ends
            s = (2 * v - 1) * (half + r)
            z = s
            rad = np.sqrt(np.clip(r ** 2 - np.clip(np.abs(s) - half, 0, None) ** 2, 0, None))
        local = np.stack([rad * np.cos(u), rad * np.sin(u), z], axis=-1)
    world = pos + local @ rot.T
    ax.plot_surface(world[..., 0], world[..., 1], world[..., 2], color=OBSTACLE_COLOUR, alpha=0.35,
                    linewidth=0)


def _limits(points, scene) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the 3-D box: the trajectories and goal, and the obstacles up to one data extent beyond
    them (a wall much wider than the run would otherwise shrink the paths to a corner)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = max(float(np.max(hi - lo)), 2e-3)
    for ob in (scene.obstacles if scene is not None else ()):
        reach = np.abs(rotation(ob.euler)) @ _half_extent(ob)
        pos = np.asarray(ob.position, float)
        lo = np.minimum(lo, np.maximum(pos - reach, points.min(axis=0) - pad))
        hi = np.maximum(hi, np.minimum(pos + reach, points.max(axis=0) + pad))
    # A flat run (a planar arm) still gets a box of some depth: at least a tenth of the largest side.
    grow = np.maximum(0.1 * float(np.max(hi - lo)) - (hi - lo), 0) / 2 + 0.02 * float(np.max(hi - lo))
    return lo - grow, hi + grow


def _half_extent(ob) -> np.ndarray:
    size = np.asarray(ob.size, float)
    if ob.shape == "box":
        return size
    if ob.shape == "sphere":
        return np.full(3, size[0])
    return np.array([size[0], size[0], size[1] + (size[0] if ob.shape == "capsule" else 0.0)])


def plot_comparison(records: Mapping[str, str | os.PathLike | Mapping], *, scene=None, title: str | None = None,
                    fig: Figure | None = None) -> Figure:
    """The Fig. 4-style comparison: (a) tip trajectories in 3-D, (b) position error against time.

    Args:
        records: label ("MFI", "APF", ...) -> record folder, Record, or dict of log arrays with at least
            ``time`` (T,) s, ``tip_measured`` (T, 3) m and ``goal`` (3,) m.
        scene: a :class:`mjsoft.scene.Scene` whose obstacles to draw; default the first record's task.
        title: figure title.
        fig: a figure to draw into (e.g. ``pyplot.figure()`` to show it); default a new
            ``matplotlib.figure.Figure``, not registered with pyplot.

    Returns:
        The figure; :func:`save` writes it. The global matplotlib backend and pyplot are left alone.
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    if not records:
        raise ValueError("plot_comparison needs at least one record")
    runs = {}
    for name, value in records.items():
        log, rec_scene = _log_and_scene(value)
        scene = scene if scene is not None else rec_scene
        runs[name] = log
    goal = next((np.asarray(log["goal"], float) for log in runs.values()
                 if "goal" in log and np.all(np.isfinite(log["goal"]))), None)

    fig = fig if fig is not None else Figure(figsize=(11, 4.6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    points = [goal[None]] if goal is not None else []
    others = iter(OTHER_COLOURS)
    handles = []
    for name, log in runs.items():
        colour = COLOURS.get(name) or next(others, "k")
        tip = np.asarray(log["tip_measured"], float)
        t = np.asarray(log["time"], float)
        ok = np.all(np.isfinite(tip), axis=1)
        tip, t = tip[ok], t[ok]
        if not len(tip):
            continue
        points.append(tip)
        handles += ax3.plot(tip[:, 0], tip[:, 1], tip[:, 2], color=colour, lw=1.6, label=name)
        ax3.scatter(*tip[0], color=colour, marker="o", s=18, depthshade=False)
        ax3.scatter(*tip[-1], color=colour, marker="x", s=30, depthshade=False)
        g = np.asarray(log.get("goal", goal), float) if goal is not None else None
        if g is not None:
            ax2.plot(t - t[0], 1e3 * np.linalg.norm(tip - g, axis=1), color=colour, lw=1.6, label=name)
    handles += [Line2D([], [], color="0.3", marker="o", ls="none", ms=5, label="start"),
                Line2D([], [], color="0.3", marker="x", ls="none", ms=6, label="end")]
    if goal is not None:
        handles.append(ax3.scatter(*goal, color=GOAL_COLOUR, edgecolor="k", linewidth=0.5, marker="*", s=140,
                                   label="goal", depthshade=False))
    if points:
        lo, hi = _limits(np.concatenate(points), scene)
        if scene is not None:
            for ob in scene.obstacles:
                _draw_obstacle(ax3, ob, lo, hi)
            if scene.obstacles:
                handles.append(Patch(facecolor=OBSTACLE_COLOUR, alpha=0.35, label="obstacle"))
        ax3.set_xlim(lo[0], hi[0])
        ax3.set_ylim(lo[1], hi[1])
        ax3.set_zlim(lo[2], hi[2])
        ax3.set_box_aspect(tuple(hi - lo))  # equal scale: a metre is as long on every axis
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("(a) tip trajectory")
    ax3.legend(handles=handles, loc="upper left", fontsize=8)
    if scene is not None and getattr(scene, "goal_tolerance", None):
        ax2.axhline(1e3 * scene.goal_tolerance, color="0.5", ls="--", lw=0.8, label="tolerance")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("position error (mm)")
    ax2.set_title("(b) position error")
    ax2.set_ylim(bottom=0)
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def save(fig: Figure, *paths: str | os.PathLike, dpi: int = 150) -> list[pathlib.Path]:
    """Write ``fig`` to each path (the format from its suffix: .png, .svg, .pdf) through the Agg canvas,
    each atomically (a temporary sibling, then a rename). Returns the paths."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    written = []
    for path in map(pathlib.Path, paths):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
        try:
            canvas.print_figure(tmp, dpi=dpi, format=path.suffix[1:].lower() or "png")
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        written.append(path)
    return written


def plot_validation(result: dict, *, fig: Figure | None = None) -> Figure:
    """Tip / body error against the largest segment bending angle, and rod vs kinematic shapes; ``fig`` as
    in :func:`plot_comparison`. Returns the figure."""
    shapes = result.get("shapes", [])
    fig = fig if fig is not None else Figure(figsize=(15, 4.8))
    axes = fig.subplots(1, 3)
    ps = result["per_sample"]
    ax = axes[0]
    ax.scatter(np.degrees(ps["max_bend_rad"]), ps["tip_error_mm"], s=12, label="tip")
    ax.scatter(np.degrees(ps["max_bend_rad"]), ps["body_error_mm"], s=12, marker="x", label="body points (max)")
    ax.axhline(0.01 * result["arm_length_m"] * 1e3, color="r", lw=0.8, ls="--", label="1 % of arm length")
    ax.set_xlabel("largest segment bending angle (deg)")
    ax.set_ylabel("error vs modal kinematics (mm)")
    title = f"{result['arm']} {result['plant']}" + (f" ({result['pressure_map']})" if "pressure_map" in result
                                                    else "") + f", gravity {'on' if result['gravity'] else 'off'}"
    ax.set_title(title)
    ax.legend(fontsize=8)
    for ax, (c, label) in zip(axes[1:], ((0, "x"), (1, "y"))):
        for k, sh in enumerate(shapes):
            rod, kin = np.array(sh["rod"]), np.array(sh["kinematics"])
            line, = ax.plot(kin[:, c], kin[:, 2], lw=1.5, label="kinematics" if k == 0 else None)
            ax.plot(rod[:, c], rod[:, 2], "o", ms=3, color=line.get_color(), mfc="none",
                    label="MuJoCo discs" if k == 0 else None)
        ax.set_xlabel(f"{label} (m)")
        ax.set_ylabel("z (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"shapes, {label}-z projection")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
