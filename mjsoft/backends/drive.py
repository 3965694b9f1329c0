"""``mjsoft drive`` (run a policy or replay a record on the rig) and ``mjsoft fake-device``.

    mjsoft fake-device --pty                      # prints the pty path; Ctrl-C to stop
    mjsoft drive --port /dev/ttyACM0 --replay renders/<record>     # asks before arming
    mjsoft drive --dry-run --replay q.npy --out renders/try1      # in-process fake board

A run writes a record folder: ``log.npz`` (q_command, q_clipped, p_target, p_guarded, p_measured
(T, 3N), flags, t, seq, missed), ``frames.json`` (every frame on the wire, both directions, with
the host's events) and ``metrics.json`` (summary; ``status`` is "done", "fault" or "interrupted").
"""

from __future__ import annotations

import datetime
import json
import math
import os
import pathlib
import sys
import time

import numpy as np

from mjsoft import argtypes
from mjsoft.errors import MjsoftError


# --- commands to send ----------------------------------------------------------------------------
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


def task_commands(task_name: str, *, max_steps: int | None = None, seed: int = 0):
    """Length commands from the MFI policy on the task, run open loop on the model.

    As in the paper's experiment (Sec. V-B), the controller runs on the model (the obstacle is
    simulated, sensed only within r_l2) and the chamber lengths it integrates (Eq. (24) -> q) go
    to the rig. Uses, imported lazily: ``mjsoft.tasks.load_task`` (a Task with ``.arm``,
    ``.control_dt``, ``.controller_overrides("mfi")``), ``mjsoft.suite.make_environment(task,
    random=, plant="kinematic")`` (a dm_control Environment whose action is the commanded chamber
    lengths (3N,), m) and ``mjsoft.navigation.MFIPolicy(arm, dt=, params=)`` (``TimeStep -> q``).

    Returns (arm, dt, commands): the task's arm, its control period (s) and an iterator of (3N,)
    arrays, one per control step, until the episode ends or ``max_steps``.
    """
    try:
        from mjsoft import suite, tasks
        from mjsoft.navigation import MFIPolicy
    except ImportError as err:
        raise MjsoftError(f"--task needs the task suite and the navigation policy ({err}); "
                          "use --replay", key="--task") from None
    task = tasks.load_task(task_name)
    if task.arm.planar:
        raise MjsoftError(f"task '{task.name}' has a planar base; the rig's base is fixed", key="--task")
    env = suite.make_environment(task, random=seed, plant="kinematic")
    dt = float(task.control_dt)
    policy = MFIPolicy(task.arm, dt=dt, sensing=task.sensing, params=task.controller_overrides("mfi"))

    def commands():
        ts = env.reset()
        k = 0
        while not ts.last() and (max_steps is None or k < max_steps):
            q = np.asarray(policy(ts), dtype=float)
            ts = env.step(q)
            yield q.copy()
            k += 1

    return task.arm, dt, commands()


def run_commands(backend, commands, *, dt: float, clock=time.monotonic, sleep=time.sleep,
                 on_report=None, heartbeat: float | None = None) -> int:
    """Send each command once per period ``dt`` (late steps are not caught up). Returns the count.

    While waiting longer than ``heartbeat`` (default the protocol's HEARTBEAT_S) it calls
    ``backend.read()`` so that a slow replay does not trip the board's watchdog.
    """
    from mjsoft.backends.protocol import HEARTBEAT_S
    beat = HEARTBEAT_S if heartbeat is None else heartbeat
    t0 = clock()
    k = 0
    for k, q in enumerate(commands, start=1):
        report = backend.command(q)
        if on_report is not None:
            on_report(k, report)
        while (wait := t0 + k * dt - clock()) > 0:
            if wait <= beat:
                sleep(wait)
                break
            sleep(beat)
            backend.read()
    return k


# --- the record ------------------------------------------------------------------------------------
def _jsonable(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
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


def write_record(out: pathlib.Path, log: list[dict], metrics: dict, n: int) -> pathlib.Path:
    """log.npz + frames.json + metrics.json into ``out`` (each file written then renamed)."""
    from mjsoft.backends.base import log_arrays
    out.mkdir(parents=True, exist_ok=True)
    arrays = log_arrays(log, n)
    tmp = out / ".log.npz.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, out / "log.npz")
    for name, obj in (("frames.json", log), ("metrics.json", metrics)):
        tmp = out / f".{name}.tmp"
        tmp.write_text(json.dumps(_jsonable(obj), indent=1 if name == "metrics.json" else None) + "\n")
        os.replace(tmp, out / name)
    return out


# --- the commands -------------------------------------------------------------------------------------
def _confirm(port: str, ident, arm, source: str, assume_yes: bool) -> None:
    if assume_yes:
        return
    if not sys.stdin.isatty():
        raise MjsoftError("refusing to arm a real rig without confirmation: run in a terminal or pass --yes",
                          file=port)
    print(f"board on {port}: firmware {ident.firmware}, protocol {ident.protocol}, "
          f"{ident.n_channels} channels, ceiling {ident.p_max / 1e3:.0f} kPa", file=sys.stderr)
    print(f"about to arm and drive '{arm.name}' from {source}. Keep a hand on the supply valve.",
          file=sys.stderr)
    answer = input("type 'arm' to arm the rig: ").strip().lower()
    if answer != "arm":
        raise MjsoftError("not confirmed; nothing was armed", file=port)


def drive(args) -> int:
    """Handler of ``mjsoft drive``."""
    from mjsoft.arm import load_arm
    from mjsoft.backends.base import DeviceFault, log_arrays
    from mjsoft.backends.pipeline import DEFAULT_DT, MAX_DT, InvalidCommand
    from mjsoft.backends.pneumatic import PneumaticBackend
    from mjsoft.backends.protocol import WATCHDOG_S

    arm = load_arm(args.arm)
    if arm.planar:
        raise MjsoftError("the rig has a fixed base; pick a fixed-base arm", key="--arm")
    if (args.port is None) == (not args.dry_run):
        raise MjsoftError("give exactly one of --port URL or --dry-run", key="--port")
    if args.fault and not args.dry_run:
        raise MjsoftError("--fault injects faults into the fake board: only with --dry-run", key="--fault")
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S")
    out = pathlib.Path(args.out) if args.out else pathlib.Path("renders") / f"{stamp}_drive"
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise MjsoftError(f"{str(out)!r} exists{'' if out.is_dir() else ' as a file'}: the record needs a new "
                          "or empty folder", key="--out")
    if args.dt is not None and not 0 < args.dt <= MAX_DT:
        raise MjsoftError(f"must lie in (0, {MAX_DT:g}] s, got {args.dt}", key="--dt")
    if not 0 < args.ack_timeout <= WATCHDOG_S:
        raise MjsoftError(f"must lie in (0, {WATCHDOG_S:g}] s (the board's watchdog), got {args.ack_timeout}",
                          key="--ack-timeout")
    dt = args.dt
    if args.replay:
        commands, meta = load_commands(args.replay, arm.n_chambers)
        if dt is None:
            dt = meta.get("dt", DEFAULT_DT)
            if dt > MAX_REPLAY_DT:
                raise MjsoftError(f"the record's period {dt:g} s is above {MAX_REPLAY_DT:g} s: not a command "
                                  "stream (give --dt to replay its rows at another period)", file=args.replay)
            if dt > MAX_DT:
                commands, dt = resample(commands, dt, DEFAULT_DT), DEFAULT_DT
        if args.steps:
            commands = commands[: args.steps]
        source = f"replay {args.replay} ({len(commands)} frames)"
    else:
        arm, task_dt, commands = task_commands(args.task, max_steps=args.steps, seed=args.seed)
        dt = task_dt if dt is None else dt
        if dt > MAX_DT:
            raise MjsoftError(f"the task's control period {dt:g} s is above {MAX_DT:g} s; give --dt", key="--task")
        source = f"task {args.task}"

    board = None
    port = args.port
    if args.dry_run:
        from mjsoft.backends.fake_device import FakeRegulatorBoard, Faults
        board = FakeRegulatorBoard.on_pty(n_channels=arm.n_chambers, p_max=arm.pressure_max,
                                          faults=Faults.parse(args.fault)).start()
        port = board.port
    backend = PneumaticBackend(arm, port, pressure_map=args.map, dt=dt, slew_rate=args.slew_rate,
                               ack_timeout=args.ack_timeout, auto_arm=False)
    metrics = {"status": "interrupted", "source": source, "port": port, "dry_run": bool(args.dry_run),
               "arm": arm.name, "map": args.map, "dt": dt, "slew_rate": args.slew_rate,
               "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
               "command": sys.argv[1:]}
    error: Exception | None = None
    try:
        with backend:
            ident = backend.identity
            metrics["device"] = {"firmware": ident.firmware, "protocol": ident.protocol,
                                 "n_channels": ident.n_channels, "p_max": ident.p_max}
            _confirm(port, ident, arm, source, args.yes or args.dry_run)
            backend.arm(clear_fault=args.clear_fault)

            def progress(k, report):
                if not args.quiet and k % 50 == 0:
                    print(f"frame {k}: p = {np.round(report.p_guarded / 1e3, 1).tolist()} kPa",
                          file=sys.stderr)

            run_commands(backend, commands, dt=dt, on_report=progress)
        metrics["status"] = "done"
    except (DeviceFault, InvalidCommand) as err:
        metrics["status"] = "fault"
        metrics["fault"] = str(err)
        error = err
    except MjsoftError as err:
        metrics["status"] = "refused"
        metrics["fault"] = str(err)
        error = err
    finally:
        if board is not None:
            board.stop()
        metrics["ended"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        if backend.identity is not None:     # a board answered: what happened is worth a record
            metrics.update(summarize(log_arrays(backend.log(), arm.n_chambers), p_max=backend.pipeline.p_max,
                                     max_step=backend.pipeline.max_step))
            write_record(out, backend.log(), metrics, arm.n_chambers)
            print(f"record: {out}")
    if error is not None:
        if isinstance(error, InvalidCommand):
            raise MjsoftError(f"{error}; the rig has been vented", key="q_command")
        raise error
    return 0


def fake_device(args) -> int:
    """Handler of ``mjsoft fake-device``."""
    from mjsoft.arm import load_arm
    from mjsoft.backends.fake_device import serve
    arm = load_arm(args.arm)
    return serve(tcp=args.tcp, faults=args.fault,
                 n_channels=args.channels or arm.n_chambers,
                 p_max=args.p_max if args.p_max is not None else arm.pressure_max,
                 protocol=args.protocol, tau=args.tau)


def add_cli(sub) -> None:
    from mjsoft.backends import protocol as P
    from mjsoft.backends.fake_device import Faults
    from mjsoft.backends.pipeline import DEFAULT_SLEW_RATE

    d = sub.add_parser("drive", help="drive the pneumatic rig with a policy or a recorded command stream",
                       description="Run the navigation policy (--task) or replay recorded chamber lengths "
                       "(--replay) on the rig through the safety pipeline; writes a run record.")
    d.add_argument("--port", help="serial URL: /dev/ttyACM0, a pty path, socket://host:port")
    d.add_argument("--dry-run", action="store_true", help="start a fake board in-process instead of a port")
    src = d.add_mutually_exclusive_group(required=True)
    src.add_argument("--task", help="task name or TOML file: run the navigation policy")
    src.add_argument("--replay", help="record folder (log.npz q_command), or a .npz/.npy/.csv of (T, 3N) m")
    d.add_argument("--arm", default="proto2", help="arm name or TOML file (default proto2; --task uses the task's)")
    d.add_argument("--seed", type=argtypes.seed, default=0, help="--task: the episode's random seed")
    d.add_argument("--map", default="paper", choices=("paper", "calibrated"), help="pressure map")
    d.add_argument("--dt", type=argtypes.positive_float, default=None,
                   help="control period, s, at most 0.1 (default: the record's dt, else 0.02; a coarser "
                   "record is resampled to 0.02)")
    d.add_argument("--slew-rate", type=argtypes.positive_float, default=DEFAULT_SLEW_RATE,
                   help="largest pressure rate, Pa/s")
    d.add_argument("--ack-timeout", type=argtypes.positive_float, default=0.1,
                   help="s to wait for each acknowledgement, at most the board's 0.25 s watchdog")
    d.add_argument("--steps", type=argtypes.positive_int, default=None, help="stop after this many frames")
    d.add_argument("--out", help="record folder (default renders/<UTC time>_drive)")
    d.add_argument("--yes", action="store_true", help="arm without asking (scripts)")
    d.add_argument("--clear-fault", action="store_true", help="clear a fault the board has latched, then arm")
    d.add_argument("--fault", action="append", default=[], metavar="NAME[=N]",
                   help=f"with --dry-run: inject a fault into the fake board ({', '.join(Faults.NAMES)})")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=drive)

    f = sub.add_parser("fake-device", help="serve a fake regulator board on a pty or loopback TCP",
                       description="The firmware side of protocol v1 in Python with a first-order "
                       "pressure lag; prints the URL to give to 'mjsoft drive --port'.")
    where = f.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (default)")
    where.add_argument("--tcp", metavar="HOST:PORT", help="serve on TCP, e.g. 127.0.0.1:5555")
    f.add_argument("--arm", default="proto2", help="take channel count and ceiling from this arm")
    f.add_argument("--channels", type=argtypes.positive_int, default=None, help="override the channel count")
    f.add_argument("--p-max", type=argtypes.positive_float, default=None, help="override the ceiling, Pa")
    f.add_argument("--protocol", type=int, default=P.PROTOCOL_VERSION, help="protocol version to announce")
    f.add_argument("--tau", type=argtypes.positive_float, default=0.05, help="regulator time constant, s")
    f.add_argument("--fault", action="append", default=[], metavar="NAME[=N]",
                   help=f"inject a fault: {', '.join(Faults.NAMES)}")
    f.set_defaults(func=fake_device)
