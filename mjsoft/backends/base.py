"""The one Backend interface that the simulation and the pneumatic rig both implement.

    with SimBackend(arm) as plant:          # or PneumaticBackend(arm, "/dev/ttyACM0")
        report = plant.command(q)           # chamber lengths (3N,), m -> Report
        telemetry = plant.read()
    # leaving the block always vents and closes: normal exit, exception, SIGINT, SIGTERM, SIGHUP

Every command frame is logged (commanded, clipped, mapped, guarded and measured values);
:meth:`Backend.log` returns that list and :func:`log_arrays` stacks it for a run record.
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import math
import signal
import threading

import numpy as np

from mjsoft.errors import MjsoftError


class DeviceFault(MjsoftError):
    """The rig (or the plant) stopped being safe to drive: it has been vented. One line for people."""


@dataclasses.dataclass(frozen=True)
class Report:
    """What one ``command()`` did. Arrays are (3N,); pressures Pa, lengths m."""

    seq: int
    t: float                    # s since the backend opened
    q_command: np.ndarray
    q_clipped: np.ndarray
    p_target: np.ndarray
    p_guarded: np.ndarray       # sent on the wire / to the plant
    p_measured: np.ndarray      # NaN when the acknowledgement was missed
    flags: dict                 # name -> bool (3N,): length_clipped, ceiling, floor, slew
    state: str                  # device state after the frame: VENTED, ARMED, FAULT
    missed: bool = False        # no acknowledgement for this frame (tolerated)

    @property
    def saturated(self) -> bool:
        return bool(any(np.any(v) for v in self.flags.values()))


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """A read-out without a new setpoint."""

    t: float
    p_measured: np.ndarray      # Pa (3N,)
    q_measured: np.ndarray      # m (3N,): the sim's chamber lengths, the rig's map inverse
    state: str
    fault: str = "NONE"
    tip: np.ndarray | None = None   # sim only, m (3,)


_FRAME_ARRAYS = ("q_command", "q_clipped", "p_target", "p_guarded", "p_measured")
_FLAG_ARRAYS = ("length_clipped", "ceiling", "floor", "slew")


def report_entry(report: Report, **extra) -> dict:
    """A command frame as a log entry (JSON-ready lists; NaN becomes None)."""
    entry = {"kind": "set", "seq": report.seq, "t": report.t, "state": report.state,
             "missed": report.missed}
    for name in _FRAME_ARRAYS:
        entry[name] = [None if not math.isfinite(v) else float(v) for v in getattr(report, name)]
    for name in _FLAG_ARRAYS:
        entry[name] = [bool(v) for v in report.flags[name]]
    entry.update(extra)
    return entry


def log_arrays(log: list[dict], n: int | None = None) -> dict[str, np.ndarray]:
    """Stack the command frames of a log: q_command, p_guarded ... (T, 3N); t, seq, missed (T,).

    ``n`` (3N) fixes the width when the log has no command frame yet.
    """
    sets = [e for e in log if e.get("kind") == "set"]
    width = len(sets[0]["q_command"]) if sets else int(n or 0)
    out: dict[str, np.ndarray] = {}
    for name in _FRAME_ARRAYS:
        rows = [[np.nan if v is None else v for v in e[name]] for e in sets]
        out[name] = np.array(rows, dtype=float).reshape(len(sets), width)
    for name in _FLAG_ARRAYS:
        out[name] = np.array([e[name] for e in sets], dtype=bool).reshape(len(sets), width)
    out["t"] = np.array([e["t"] for e in sets], dtype=float)
    out["seq"] = np.array([e["seq"] for e in sets], dtype=np.int64)
    out["missed"] = np.array([e["missed"] for e in sets], dtype=bool)
    return out


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class SignalFlag:
    """Inside the block SIGINT, SIGTERM and SIGHUP only record themselves (``signum``: the first one).

    A handler that sets a flag cannot cut anything short, whichever thread the signal lands on: the
    code in the block checks the flag where stopping is safe. Only the main thread owns signal
    handlers; elsewhere the block runs unprotected. ``reraise=True`` delivers the recorded signal
    again after the old handlers are back (a vent held a Ctrl-C until it was done).
    """

    def __init__(self, reraise: bool = False):
        self.signum: int | None = None
        self.reraise = reraise
        self.raising = False          # True: SIGINT raises KeyboardInterrupt as usual (a prompt)
        self._old: dict = {}

    def _record(self, signum, frame) -> None:
        if self.raising and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if self.signum is None:
            self.signum = signum

    def __enter__(self) -> SignalFlag:
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._record) for s in STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> bool:
        for s, handler in self._old.items():
            signal.signal(s, handler)
        if self._old and self.reraise and self.signum is not None:
            signal.raise_signal(self.signum)
        return False


@contextlib.contextmanager
def signals_raise():
    """Inside the block SIGTERM and SIGHUP raise SystemExit(128 + signum) (SIGINT already raises
    KeyboardInterrupt), so ``with backend:`` unwinds and vents. A handler someone else installed
    (``mjsoft drive``'s :class:`SignalFlag`) is left alone."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _terminate(signum, frame):
        raise SystemExit(128 + signum)

    old = {s: signal.signal(s, _terminate) for s in (signal.SIGTERM, signal.SIGHUP)
           if signal.getsignal(s) == signal.SIG_DFL}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


class Backend(abc.ABC):
    """A plant that takes chamber-length commands: the MuJoCo model or the pneumatic rig.

    Use it as a context manager: entering opens (and, unless ``auto_arm=False``, arms);
    leaving vents and closes, whatever the reason. Subclasses implement the methods below
    and share :class:`mjsoft.backends.pipeline.CommandPipeline` for the command stream.
    """

    auto_arm: bool = True

    @abc.abstractmethod
    def open(self) -> None:
        """Connect (rig: serial port and handshake) or build the plant (sim)."""

    @abc.abstractmethod
    def arm(self) -> None:
        """Allow non-zero pressures (rig: explicit ARM frame). Idempotent."""

    @abc.abstractmethod
    def command(self, lengths) -> Report:
        """Send one chamber-length command (3N,), m. Raises InvalidCommand (nothing sent) or DeviceFault."""

    @abc.abstractmethod
    def read(self) -> Telemetry:
        """Measured state without a new setpoint (the rig's heartbeat)."""

    @abc.abstractmethod
    def vent(self) -> bool:
        """Drop every pressure to zero now. Never raises for a lost link: it tries, logs, and
        returns whether the vent was confirmed."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the port / plant. Vent first."""

    @abc.abstractmethod
    def log(self) -> list[dict]:
        """Every frame so far, as JSON-ready dicts (see :func:`report_entry`)."""

    def __enter__(self):
        self._signals = signals_raise()
        self._signals.__enter__()
        try:
            self.open()
            if self.auto_arm:
                self.arm()
        except BaseException:
            self._leave()
            raise
        return self

    def __exit__(self, exc_type, exc, tb):
        self._leave()
        return False

    def _leave(self) -> None:
        try:
            with SignalFlag(reraise=True):      # a second Ctrl-C waits until the vent is done
                try:
                    self.vent()
                finally:
                    self.close()
        finally:
            signals = getattr(self, "_signals", None)
            if signals is not None:
                self._signals = None
                signals.__exit__(None, None, None)
