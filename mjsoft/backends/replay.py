"""Driving a backend from a command stream, and the rig's run record. No suite, no navigation: the
caller hands over the commands (an array read by :func:`load_commands`, or any iterable of (3N,)
length arrays, a policy's output for instance).

* :func:`load_commands`, :func:`resample` -- a recorded stream, at the control period.
* :func:`run_commands` -- one command per period in real time: a late frame is dropped, never caught
  up, and a heartbeat goes out after 80 ms without a frame (the board is promised one every 100 ms).
* :class:`RigRecord` -- the record folder of a rig run, in the simulation's record format (it loads
  with :func:`mjsoft.record.load_record`), safe against a kill: ``task.toml``, ``params.json``,
  ``versions.json`` and ``metrics.json`` status "partial" from the start, ``frames.jsonl`` (every line
  on the wire and every host event, flushed as it happens); on :meth:`RigRecord.finish` ``log.npz``
  and the final ``metrics.json``, each written to a temporary name and renamed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import time

import numpy as np

from mjsoft.errors import MjsoftError


# --- commands to send ---------------------------------------------------------------------------
def load_commands(path: str | os.PathLike, n: int) -> tuple[np.ndarray, dict]:
    """Length commands (T, n), m, from a record folder (log.npz ``q_command`` + metrics.json),
    an .npz with ``q_command``, an .npy, or a .csv (comma separated, optional header line).

    Returns (q, meta): meta is the record's metrics.json (empty for plain files) with ``dt`` set
    when the record tells the control period (metrics or params.json ``dt``/``control_dt``, else
    the spacing of log.npz ``time``).
    Raises MjsoftError naming the file for anything unreadable, mis-shaped or non-finite.
    """
    p = pathlib.Path(path)
    meta: dict = {}
    key = None
    try:
        if p.is_dir():
            log = p / "log.npz"
            if not log.is_file():
                raise MjsoftError("a record folder needs log.npz", file=str(p))
            for name in ("params.json", "metrics.json"):
                if (p / name).is_file():
                    loaded = json.loads((p / name).read_text())
                    meta.update(loaded if isinstance(loaded, dict) else {})
            p, key = log, "q_command"
        if p.suffix == ".npz":
            key = "q_command"
            with np.load(p) as data:
                if key not in data:
                    raise MjsoftError(f"no array 'q_command' (has: {', '.join(data.files)})", file=str(p))
                q = _real(data[key], p, key)
                if "time" in data and data["time"].size > 1:
                    meta.setdefault("time_step", float(np.median(np.diff(data["time"]))))
        elif p.suffix == ".npy":
            q = _real(np.load(p), p)
        elif p.suffix == ".csv":
            q = _read_csv(p, n)
        elif not p.exists():
            raise MjsoftError("no such file or record folder", file=str(p))
        else:
            raise MjsoftError("replay needs a record folder, .npz, .npy or .csv", file=str(p))
    except (OSError, ValueError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MjsoftError(f"cannot read commands: {err}", file=str(p)) from None
    if q.ndim != 2 or q.shape[1] != n or q.shape[0] == 0:
        raise MjsoftError(f"expected lengths of shape (T, {n}), got {q.shape}", file=str(p), key=key)
    bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
    if bad.size:
        raise MjsoftError(f"row {bad[0]} has non-finite lengths", file=str(p), key=key)
    for name in ("dt", "control_dt", "control_timestep", "time_step"):
        value = meta.get(name)
        if isinstance(value, (int, float)) and value > 0 and math.isfinite(value):
            meta["dt"] = float(value)
            break
    return q, meta


MAX_REPLAY_DT = 1.0   # s, the coarsest command stream a replay accepts (resampled to the control period)


def resample(q: np.ndarray, dt_in: float, dt_out: float) -> np.ndarray:
    """Commands (T, n) at period ``dt_in`` as a stream at ``dt_out`` <= ``dt_in``, linear between rows
    over the same duration: a coarse record replays at its own speed in small pressure steps."""
    if len(q) < 2 or dt_out >= dt_in:
        return q
    t_in = np.arange(len(q)) * dt_in
    t_out = np.arange(int(np.floor(t_in[-1] / dt_out + 1e-9)) + 1) * dt_out
    return np.stack([np.interp(t_out, t_in, q[:, j]) for j in range(q.shape[1])], axis=1)


def _real(a, p, key=None) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind not in "biuf":
        raise MjsoftError(f"lengths must be real numbers, got dtype {a.dtype}", file=str(p), key=key)
    return a.astype(float)


def _read_csv(p: pathlib.Path, n: int) -> np.ndarray:
    """Rows of ``n`` comma-separated lengths; an optional first line of column names."""
    rows = []
    first = True
    for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = [float(c) for c in line.split(",")]
        except ValueError:
            if first:
                first = False
                continue                                 # the header line
            raise MjsoftError(f"line {i} is not {n} comma-separated numbers: {line[:60]!r}", file=str(p)) from None
        first = False
        if len(row) != n:
            raise MjsoftError(f"line {i} has {len(row)} values, expected {n} (one per chamber)", file=str(p))
        rows.append(row)
    if not rows:
        raise MjsoftError(f"no rows of {n} comma-separated lengths", file=str(p))
    return np.array(rows, dtype=float)


@dataclasses.dataclass
class Paced:
    """What :func:`run_commands` did: frames sent, late frames dropped, whether ``stop`` ended it."""

    sent: int = 0
    dropped: int = 0
    heartbeats: int = 0
    stopped: bool = False


def run_commands(backend, commands, *, dt: float, clock=time.monotonic, sleep=time.sleep,
                 on_report=None, heartbeat: float | None = None, stop=None) -> Paced:
    """Send command k at ``t0 + k·dt`` (real time, ``clock``). A command whose slot has passed when
    it comes up is dropped (the stream stays in real time; nothing is sent back to back to catch
    up). While waiting for a slot, ``backend.read()`` (a heartbeat) goes out whenever ``heartbeat``
    (default HOST_IDLE_S) has passed since the last frame, so the board's watchdog stays fed.
    ``stop()`` (e.g. a signal flag) is checked before every frame; True ends the run.
    """
    from mjsoft.backends.protocol import HOST_IDLE_S
    beat = HOST_IDLE_S if heartbeat is None else heartbeat
    done = Paced()
    t0 = last = clock()
    for k, q in enumerate(commands):
        if clock() >= t0 + (k + 1) * dt:        # late: its slot is over
            done.dropped += 1
            continue
        while (now := clock()) < t0 + k * dt - 1e-6:
            if stop is not None and stop():
                break
            if now >= last + beat - 1e-6:
                last = now
                backend.read()
                done.heartbeats += 1
            else:
                sleep(min(t0 + k * dt, last + beat) - now)
        if stop is not None and stop():
            done.stopped = True
            break
        last = clock()
        report = backend.command(q)
        done.sent += 1
        if on_report is not None:
            on_report(done.sent, report)
    return done


# --- the record ------------------------------------------------------------------------------------
def jsonable(obj):
    """``obj`` with numpy types as Python ones and non-finite floats as None (strict JSON)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    return obj


def summarize(arrays: dict, *, p_max: float, max_step: float) -> dict:
    """Headline numbers of a drive log (what the tests and a reader check first)."""
    pg = arrays["p_guarded"]
    steps = np.abs(np.diff(np.vstack([np.zeros((1, pg.shape[1])), pg]), axis=0)) if len(pg) else pg
    return {
        "n_frames": int(len(pg)),
        "p_max": float(p_max),
        "max_step": float(max_step),
        "p_guarded_max": float(pg.max()) if pg.size else 0.0,
        "p_guarded_min": float(pg.min()) if pg.size else 0.0,
        "step_max": float(steps.max()) if steps.size else 0.0,
        "p_measured_max": float(np.nanmax(arrays["p_measured"])) if np.isfinite(arrays["p_measured"]).any()
        else None,
        "frames_length_clipped": int(arrays["length_clipped"].any(axis=1).sum()),
        "frames_ceiling": int(arrays["ceiling"].any(axis=1).sum()),
        "frames_slew": int(arrays["slew"].any(axis=1).sum()),
        "frames_missed": int(arrays["missed"].sum()),
    }


def check_record_folder(out: pathlib.Path) -> None:
    """A record goes to a new or empty folder, never over another one (MjsoftError naming ``--out``)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise MjsoftError(f"{str(out)!r} exists{'' if out.is_dir() else ' as a file'}: the record needs a new "
                          "or empty folder", key="--out")


class RigRecord:
    """The record folder of one rig run; survives a kill (module docstring).

    ``RigRecord(out, params, arm, task_toml=None, goal=None)`` creates ``out`` (a new or empty folder),
    ``task.toml`` (the task driven, else a comment naming the arm and the source), ``params.json``,
    ``versions.json`` and ``metrics.json`` with status "partial"; give ``record.journal`` to the backend;
    at the end :meth:`finish` writes ``log.npz`` and ``metrics.json``.

    ``log.npz`` holds the simulation's per-step fields (:data:`mjsoft.steplog.LOG_FIELDS`): ``time``,
    ``q_command``, ``tip_command`` (the kinematics of ``q_command``), ``action`` (its rate); what a rig
    does not measure is NaN (``q_measured``, ``tip_measured``) or empty (no sensed points, no qpos). The
    pressure frames (``p_target``, ``p_guarded``, ``p_measured``, the guard flags, ``seq``, ``missed``)
    are kept beside them.
    """

    FILES = ("task.toml", "params.json", "versions.json", "metrics.json", "frames.jsonl")

    def __init__(self, out: str | os.PathLike, params: dict, arm, *, task_toml: str | None = None,
                 goal=None):
        from mjsoft.record import versions, write_json
        self.path = pathlib.Path(out)
        self.arm = arm
        self.goal = np.full(3, np.nan) if goal is None else np.asarray(goal, dtype=float)
        self._created = not self.path.exists()
        check_record_folder(self.path)
        if task_toml is None:
            task_toml = (f"# a rig run of arm {arm.name!r}: {params.get('source', 'commands')}; no task was "
                         "driven\n")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            (self.path / "task.toml").write_text(task_toml)
            write_json(self.path / "params.json", jsonable({"kind": "rig", **params}))
            write_json(self.path / "versions.json", versions())
            write_json(self.path / "metrics.json", {"status": "partial", "reason": "the run did not finish "
                                                    "(killed?): frames.jsonl holds every frame sent"})
        except OSError as err:
            raise MjsoftError(f"cannot write the record: {err.strerror or err}", file=str(self.path)) from None
        self.journal = self.path / "frames.jsonl"

    def discard(self) -> None:
        """Remove what the record wrote (a run that never reached a board)."""
        for name in self.FILES:
            (self.path / name).unlink(missing_ok=True)
        if self._created:
            try:
                self.path.rmdir()
            except OSError:
                pass

    def finish(self, log: list[dict], metrics: dict) -> pathlib.Path:
        """log.npz and the final metrics.json (status from ``metrics``), each atomically."""
        from mjsoft.backends.base import log_arrays
        from mjsoft.record import write_json, write_npz
        write_npz(self.path / "log.npz", step_log(log_arrays(log, self.arm.n_chambers), self.arm, self.goal))
        write_json(self.path / "metrics.json", jsonable(metrics))
        return self.path


def step_log(frames: dict, arm, goal) -> dict[str, np.ndarray]:
    """The command frames of a rig run (:func:`mjsoft.backends.base.log_arrays`) as a record log: the
    simulation's per-step fields first (module docstring of :class:`RigRecord`), the frames beside them."""
    from mjsoft.kinematics import point_transform
    from mjsoft.steplog import RUNNING
    q, t = frames["q_command"], frames["t"]
    T, n = q.shape
    tips = np.array([point_transform(arm, row, arm.n_segments, 1.0)[:3, 3] for row in q]).reshape(T, 3)
    action = np.zeros_like(q)
    if T > 1:
        action[1:] = np.diff(q, axis=0) / np.maximum(np.diff(t), 1e-9)[:, None]
    nan = np.full((T, n), np.nan, dtype=np.float32)
    out = {"time": t.astype(np.float64), "q_command": q.astype(np.float32), "q_measured": nan,
           "tip_command": tips.astype(np.float32), "tip_measured": np.full((T, 3), np.nan, dtype=np.float32),
           "sensed_points": np.zeros((T, 0, 3), np.float32), "sensed_valid": np.zeros((T, 0), bool),
           "action": action.astype(np.float32), "status": np.full(T, RUNNING, np.int8),
           "qpos": np.zeros((T, 0), np.float32), "goal": np.asarray(goal, dtype=np.float64)}
    out.update({k: v for k, v in frames.items() if k not in out and k != "t"})
    return out


def read_journal(path: str | os.PathLike) -> list[dict]:
    """The objects of a ``frames.jsonl``; a last line cut by a kill is skipped."""
    out = []
    for line in pathlib.Path(path).read_text(encoding="ascii", errors="replace").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
