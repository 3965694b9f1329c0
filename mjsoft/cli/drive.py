"""``mjsoft drive`` (run a policy or replay a record on the rig) and ``mjsoft fake-device``.

    mjsoft fake-device --pty                      # prints the pty path; Ctrl-C to stop
    mjsoft drive --port /dev/ttyACM0 --replay renders/<record>     # asks before arming
    mjsoft drive --dry-run --replay q.npy --out renders/try1      # in-process fake board

This module composes: it builds the suite environment and the policy for ``--task`` and hands the
rig a plain command stream (:mod:`mjsoft.backends` imports neither). A run writes a record folder
(:class:`mjsoft.backends.replay.RigRecord`, the simulation's record format: it loads with
:func:`mjsoft.record.load_record`): ``task.toml``, ``frames.jsonl``, ``log.npz``, ``params.json``,
``versions.json`` and ``metrics.json`` (``status`` done, fault, refused, interrupted; "partial" until
the run ends, so a killed run says so; ``vent_acknowledged`` always). Every exit prints one line that
says whether the VENT was acknowledged. SIGINT, SIGTERM and SIGHUP only set a flag: the run stops at
the next frame, vents (all tries) and writes the record, then exits 128 + the signal number.
"""

from __future__ import annotations

import datetime
import pathlib
import signal
import sys

import numpy as np

from mjsoft.cli import argtypes
from mjsoft.errors import MjsoftError


def task_commands(task_name: str, *, max_steps: int | None = None, seed: int = 0):
    """Length commands from the MFI policy on the task, run open loop on the model.

    As in the paper's experiment (Sec. V-B), the controller runs on the model (the obstacle is
    simulated, sensed only within r_l2) and the chamber lengths it integrates (Eq. (24) -> q) go
    to the rig. Returns (task, dt, commands): the episode's task (its drawn scene), its control
    period (s) and an iterator of (3N,) arrays, one per control step, until the episode ends or
    ``max_steps``.
    """
    from mjsoft import suite, tasks
    from mjsoft.navigation import MFIPolicy
    task = tasks.load_task(task_name)
    if task.arm.planar:
        raise MjsoftError(f"task '{task.name}' has a planar base; the rig's base is fixed", key="--task")
    env = suite.make_environment(task, random=seed, plant="kinematic")
    dt = float(task.control_dt)
    policy = MFIPolicy(task.arm, dt=dt, sensing=task.sensing, params=task.controller_overrides("mfi"))

    first = env.reset()

    def commands():
        ts, k = first, 0
        while not ts.last() and (max_steps is None or k < max_steps):
            q = np.asarray(policy(ts), dtype=float)
            ts = env.step(q)
            yield q.copy()
            k += 1

    return env.task.sampled, dt, commands()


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


def _commands(args, arm):
    """(arm, dt, commands, source, task) from --replay (task None) or --task, checked before anything
    connects."""
    from mjsoft.backends.pipeline import DEFAULT_DT, MAX_DT
    from mjsoft.backends.replay import MAX_REPLAY_DT, load_commands, resample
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
        return arm, dt, commands, f"replay {args.replay} ({len(commands)} frames)", None
    task, task_dt, commands = task_commands(args.task, max_steps=args.steps, seed=args.seed)
    dt = task_dt if dt is None else dt
    if dt > MAX_DT:
        raise MjsoftError(f"the task's control period {dt:g} s is above {MAX_DT:g} s; give --dt", key="--task")
    return task.arm, dt, commands, f"task {args.task}", task


def drive(args) -> int:
    """Handler of ``mjsoft drive``."""
    from mjsoft.arm import load_arm
    from mjsoft.backends.base import DeviceFault, SignalFlag, log_arrays
    from mjsoft.backends.pipeline import InvalidCommand, check_timing
    from mjsoft.backends.pneumatic import PneumaticBackend, vent_words
    from mjsoft.backends.replay import RigRecord, check_record_folder, run_commands, summarize

    arm = load_arm(args.arm)
    if arm.planar:
        raise MjsoftError("the rig has a fixed base; pick a fixed-base arm", key="--arm")
    if (args.port is None) == (not args.dry_run):
        raise MjsoftError("give exactly one of --port URL or --dry-run", key="--port")
    if args.fault and not args.dry_run:
        raise MjsoftError("--fault injects faults into the fake board: only with --dry-run", key="--fault")
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S")
    out = pathlib.Path(args.out) if args.out else pathlib.Path("renders") / f"{stamp}_drive"
    check_record_folder(out)

    def check(dt):
        if args.slew_rate is None:
            args.slew_rate = arm.actuation.slew_rate
        try:
            check_timing(dt=dt, slew_rate=args.slew_rate, ack_timeout=args.ack_timeout)
        except MjsoftError as err:     # name the option, as argparse would
            raise MjsoftError(err.reason, key="--" + err.key.replace("_", "-")) from None

    if args.dt is not None:
        check(args.dt)
    arm, dt, commands, source, task = _commands(args, arm)
    check(dt)

    board = None
    port = args.port
    if args.dry_run:
        from mjsoft.backends.fake_device import FakeRegulatorBoard, Faults
        board = FakeRegulatorBoard.on_pty(n_channels=arm.n_chambers, p_max=arm.pressure_max,
                                          faults=Faults.parse(args.fault)).start()
        port = board.port
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    params = {"source": source, "port": port, "dry_run": bool(args.dry_run), "arm": arm.name,
              "map": args.map or arm.actuation.pressure_map,
              "dt": dt, "slew_rate": args.slew_rate, "ack_timeout": args.ack_timeout, "started": started,
              "command": sys.argv[1:]}
    metrics = dict(params, status="interrupted")
    flag = SignalFlag()
    backend = record = error = paced = None
    rc = 0
    with flag:                       # from here on a signal only sets the flag
        try:
            record = RigRecord(out, params, arm, task_toml=None if task is None else task.to_toml(),
                               goal=None if task is None else task.goal)
            backend = PneumaticBackend(arm, port, pressure_map=args.map, dt=dt, slew_rate=args.slew_rate,
                                       ack_timeout=args.ack_timeout, auto_arm=False, journal=record.journal)
            with backend:
                ident = backend.identity
                metrics["device"] = {"firmware": ident.firmware, "protocol": ident.protocol,
                                     "n_channels": ident.n_channels, "p_max": ident.p_max}
                flag.raising = True              # Ctrl-C at the question: plain KeyboardInterrupt
                try:
                    _confirm(port, ident, arm, source, args.yes or args.dry_run)
                finally:
                    flag.raising = False
                if flag.signum is None:
                    backend.arm(clear_fault=args.clear_fault)
                    paced = run_commands(backend, commands, dt=dt, on_report=_progress(args.quiet),
                                         stop=lambda: flag.signum is not None)
            metrics["status"] = "done" if flag.signum is None else "interrupted"
        except (DeviceFault, InvalidCommand) as err:
            metrics.update(status="fault", fault=str(err))
            error, rc = err, 2
        except MjsoftError as err:
            metrics.update(status="refused", fault=str(err))
            error, rc = err, 2
        except KeyboardInterrupt:
            flag.signum = flag.signum or signal.SIGINT
        except Exception as err:           # a bug: still a vented stop, a record and one line
            metrics.update(status="fault", fault=f"internal error: {type(err).__name__}: {err}")
            error, rc = err, 1
        finally:
            if board is not None:
                board.stop()
        if backend is None or backend.identity is None:     # no board answered: nothing to record
            if record is not None:
                record.discard()
            if flag.signum is None and error is not None:
                raise error
            record = None
        acked = None if backend is None else backend.vent_acknowledged
        metrics.update(vent_acknowledged=acked,
                       ended=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"))
        if paced is not None:
            metrics.update(frames_dropped=paced.dropped, heartbeats=paced.heartbeats)
        message = None if error is None else metrics["fault"]
        if flag.signum is not None:
            metrics["signal"] = signal.Signals(flag.signum).name
            if error is None:
                metrics["status"] = "interrupted"
                message, rc = f"stopped by {metrics['signal']}", 128 + flag.signum
        if record is not None:
            metrics.update(summarize(log_arrays(backend.log(), arm.n_chambers), p_max=backend.pipeline.p_max,
                                     max_step=backend.pipeline.max_step))
            try:
                record.finish(backend.log(), metrics)
                print(f"record: {out}")
            except OSError as err:          # a full disk: frames.jsonl still holds every frame
                message, rc = f"{message or 'done'}; cannot finish the record: {err.strerror or err}", 2
    words = vent_words(acked)
    if message is None:
        print(f"mjsoft drive: done, {metrics['n_frames']} frames; {words}", file=sys.stderr)
        return 0
    if "VENT" not in message:
        message = f"{message}; {words}"
    print(f"mjsoft drive: {'error: ' if rc == 2 else ''}{message}", file=sys.stderr)
    return rc


def _progress(quiet: bool):
    def progress(k, report):
        if not quiet and k % 50 == 0:
            print(f"frame {k}: p = {np.round(report.p_guarded / 1e3, 1).tolist()} kPa", file=sys.stderr)
    return progress


def fake_device(args) -> int:
    """Handler of ``mjsoft fake-device``: serve a board on a pty (or TCP) until a signal."""
    from mjsoft.arm import load_arm
    from mjsoft.backends.fake_device import FakeRegulatorBoard, Faults
    from mjsoft.backends.protocol import WATCHDOG_S
    arm = load_arm(args.arm)
    kw = dict(faults=Faults.parse(args.fault), n_channels=args.channels or arm.n_chambers,
              p_max=args.p_max if args.p_max is not None else arm.pressure_max, protocol=args.protocol,
              tau=args.tau, watchdog=WATCHDOG_S)
    if args.tcp:
        host, _, tcp_port = args.tcp.rpartition(":")
        try:
            if not tcp_port.isdigit() or not 0 <= int(tcp_port) < 65536:
                raise ValueError(f"port must be an integer in 0 .. 65535 (0: any free port), got {tcp_port!r}")
            board = FakeRegulatorBoard.on_tcp(host or "127.0.0.1", int(tcp_port),
                                              vent_on_disconnect=args.vent_on_disconnect, **kw)
        except (ValueError, OSError, OverflowError) as err:
            raise MjsoftError(f"cannot listen on {args.tcp}: {err}", key="--tcp") from None
    else:
        board = FakeRegulatorBoard.on_pty(**kw)
    print(board.port, flush=True)
    try:
        board.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        board.stop()
    return 0


def register(sub) -> None:
    """Add ``drive`` and ``fake-device`` to the ``mjsoft`` sub-command parsers."""
    from mjsoft.backends import protocol as P
    from mjsoft.backends.fake_device import Faults
    from mjsoft.backends.pipeline import MAX_DT, MAX_SLEW_RATE
    from mjsoft.pressure_map import MAPS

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
    d.add_argument("--map", default=None, choices=MAPS,
                   help="pressure map (default: the arm's actuation.pressure_map)")
    d.add_argument("--dt", type=argtypes.positive_float, default=None,
                   help=f"control period, s, at most {MAX_DT:g} (default: the record's dt, else 0.02; a coarser "
                   "record is resampled to 0.02)")
    d.add_argument("--slew-rate", type=argtypes.positive_float, default=None,
                   help=f"largest pressure rate, Pa/s, at most {MAX_SLEW_RATE:g} (default: the arm's "
                   "actuation.slew_rate)")
    d.add_argument("--ack-timeout", type=argtypes.positive_float, default=P.HOST_IDLE_S,
                   help=f"s to wait for each reply, at most and by default {P.HOST_IDLE_S:g}; with the period "
                   f"and a {P.WATCHDOG_MARGIN_S:g} s margin under the board's {P.WATCHDOG_S:g} s watchdog")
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
    f.add_argument("--vent-on-disconnect", action="store_true",
                   help="--tcp: vent when the host disconnects (default: like a USB board, the watchdog does)")
    f.set_defaults(func=fake_device)


