"""The pneumatic rig: six pressure regulators behind a board that speaks protocol v1 over serial.

The host side of docs/protocol.md: handshake (refuses a board whose protocol version, channel
count or ceiling differ from the arm's), explicit ARM, one SET per command through the shared
:class:`~mjsoft.backends.pipeline.CommandPipeline` with the slew limit per unit of real time (one
SET per period at most), fault handling (missing, corrupt or malformed replies, a loss rate, NAKs, a
reboot, a disarmed board, measured pressure above the ceiling: vent, then raise
:class:`~mjsoft.backends.base.DeviceFault` in one line saying whether the VENT was acknowledged),
and a log of every frame. With ``journal`` every line sent or received is appended to a JSON-lines
file and flushed at once, so a killed host leaves the frames that reached the wire.

There is deliberately no background heartbeat thread: if the host program hangs, the board's
watchdog must vent the rig, and a live thread would hide the hang. Call :meth:`read` (a
heartbeat) during pauses; :func:`mjsoft.backends.replay.run_commands` paces commands and does.
"""

from __future__ import annotations

import collections
import json
import math
import time

import numpy as np

from mjsoft.backends import protocol as P
from mjsoft.backends.base import Backend, DeviceFault, Report, Telemetry, report_entry
from mjsoft.backends.pipeline import CommandPipeline, check_timing
from mjsoft.errors import MjsoftError

LOSS_WINDOW, LOSS_MAX = 10, 2   # more than LOSS_MAX missed replies among the last LOSS_WINDOW frames: a fault


class PneumaticBackend(Backend):
    """The real rig (or the fake board) on a serial URL.

    Args:
        arm: :class:`mjsoft.arm.Arm`; its chamber count must equal the board's channel count and
            its ``pressure_max`` the board's ceiling.
        port: pyserial URL: ``/dev/ttyACM0``, a pty path, ``socket://host:port``.
        pressure_map: ``"paper"`` | ``"calibrated"`` | a map object.
        dt: control period, s: SETs go out on instants at least one period apart (:meth:`command`
            waits out the rest of a period), so a step of at most slew_rate × dt is at most slew_rate ×
            the real time since the previous SET.  slew_rate: Pa/s.
        ack_timeout: s to wait for each reply (:func:`check_timing`).
        missed_acks_allowed: consecutive missing or corrupt replies tolerated before a fault (the
            frame is logged as missed); more than LOSS_MAX in LOSS_WINDOW frames is a fault too.
        boot_timeout: s to wait for the board to answer HELLO (an Arduino resets on open).
        over_tolerance: measured pressure above ``ceiling·(1+tol)`` is a fault.
        auto_arm: ``with`` arms on entry (``False``: call :meth:`arm` after confirming).
        journal: a path: every line sent or received and every host event, one JSON object a line,
            flushed as it happens.  serial: an open pyserial-like object instead of ``port`` (tests).
        clock: monotonic seconds (the slew limit's real time).
    """

    def __init__(self, arm, port: str, *, pressure_map=None, dt: float | None = None,
                 slew_rate: float | None = None, ack_timeout: float = P.HOST_IDLE_S,
                 missed_acks_allowed: int = 1, boot_timeout: float = 3.0, over_tolerance: float = 0.1,
                 baudrate: int = P.BAUDRATE, auto_arm: bool = True, journal=None, serial=None,
                 clock=time.monotonic):
        dt = arm.actuation.period if dt is None else dt                  # the arm's rig settings by default
        slew_rate = arm.actuation.slew_rate if slew_rate is None else slew_rate
        check_timing(dt=dt, slew_rate=slew_rate, ack_timeout=ack_timeout)
        self.arm_params = arm
        self.port = port
        self.pipeline = CommandPipeline(arm, pressure_map, dt=dt, slew_rate=slew_rate)
        self.n = arm.n_chambers
        self.ack_timeout = float(ack_timeout)
        self.missed_allowed = int(missed_acks_allowed)
        self.boot_timeout = float(boot_timeout)
        self.over_tolerance = float(over_tolerance)
        self.baudrate = baudrate
        self.auto_arm = auto_arm
        self.clock = clock
        self.identity: P.Identity | None = None
        self.state = "CLOSED"
        self.fault = "NONE"
        self.vent_acknowledged: bool | None = None    # None: no VENT sent yet
        self.corrupt_frames = 0
        self.last_sent = -math.inf                    # clock() when the last frame went out
        self._ser = serial
        self._own_serial = serial is None
        self._journal_path = journal
        self._journal = None
        self._buf = b""
        self._seq = 0
        self._missed = 0
        self._recent: collections.deque = collections.deque(maxlen=LOSS_WINDOW)
        self._armed = False
        self._last_set = -math.inf
        self._t0 = clock()
        self._log: list[dict] = []

    # --- link -------------------------------------------------------------------------------------
    def _t(self) -> float:
        return self.clock() - self._t0

    def _event(self, entry: dict) -> dict:
        self._log.append(entry)
        self._write_journal(entry)
        return entry

    def _write_journal(self, obj: dict) -> None:
        if self._journal is not None:
            try:
                self._journal.write(json.dumps(obj, default=str) + "\n")
                self._journal.flush()
            except OSError:
                self._journal = None       # a full disk must not stop the vent

    def _next_seq(self) -> int:
        self._seq = self._seq % (P.SEQ_MOD - 1) + 1      # 1 .. 65535, skipping 0
        return self._seq

    def _send(self, line: bytes) -> None:
        # Journalled first: a host killed in between leaves a frame in the journal that may not have
        # left, never one on the wire that the journal lacks.
        self._write_journal({"t": self._t(), "tx": line.decode("ascii", "replace").rstrip()})
        try:
            self._ser.write(line)
            self._ser.flush()
        except Exception as err:  # pyserial raises several types
            raise DeviceFault(f"cannot write to the board: {err}", file=self.port) from None
        self.last_sent = self.clock()

    def _readline(self, deadline: float) -> bytes | None:
        """One line before the deadline (real time), or None."""
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._ser.timeout = min(left, 0.02)
            try:
                chunk = self._ser.read(max(1, getattr(self._ser, "in_waiting", 0) or 1))
            except Exception as err:
                raise DeviceFault(f"cannot read from the board: {err}", file=self.port) from None
            self._buf += chunk
            if len(self._buf) > 16 * P.MAX_LINE and b"\n" not in self._buf:
                self._buf = b""
        line, self._buf = self._buf.split(b"\n", 1)
        self._write_journal({"t": self._t(), "rx": line.decode("ascii", "replace").rstrip()})
        return line + b"\n"

    def _exchange(self, kind: str, *args, timeout: float | None = None):
        """Send one frame; return (seq, sent line, typed reply or None, raw reply, boot seen).

        The reply to this seq is parsed into its type (Identity, Ack, Nak); one that fails is a
        corrupt reply: counted, logged, and returned as no reply."""
        seq = self._next_seq()
        line = P.encode(kind, seq, *args)
        self._send(line)
        deadline = time.monotonic() + (self.ack_timeout if timeout is None else timeout)
        boot = False
        while True:
            raw = self._readline(deadline)
            if raw is None:
                return seq, line, None, None, boot
            try:
                f = P.parse(raw)
                if f.kind == P.BOOT:
                    P.parse_identity(f)
                    boot = True
                    self._event({"kind": "boot", "t": self._t(), "line": raw.decode("ascii").rstrip()})
                    continue
                if f.seq != seq:
                    continue                  # a stale reply to an earlier frame
                reply = (P.parse_identity(f) if f.kind == P.ID else P.parse_ack(f, self.n) if f.kind == P.ACK
                         else P.parse_nak(f) if f.kind == P.NAK else None)
                if reply is None:
                    raise P.FrameError("FORMAT", f"{f.kind} is not a reply")
                return seq, line, reply, raw, boot
            except P.FrameError as err:
                self.corrupt_frames += 1
                self._event({"kind": "corrupt", "t": self._t(), "line": raw.decode("ascii", "replace").rstrip(),
                             "reason": str(err)})

    def _entry(self, kind, seq, sent, raw, **extra) -> dict:
        return self._event({"kind": kind, "seq": seq, "t": self._t(), "sent": sent.decode("ascii").rstrip(),
                            "reply": None if raw is None else raw.decode("ascii", "replace").rstrip(), **extra})

    def _missing(self, what: str) -> str | None:
        """Count a missing reply; the fault reason once too many are missing, else None."""
        self._missed += 1
        self._recent.append(True)
        if self._missed > self.missed_allowed:
            return (f"no valid reply to {self._missed} frames in a row (last {what}, timeout {self.ack_timeout:g} s, "
                    f"{self.corrupt_frames} corrupt frames so far)")
        if sum(self._recent) > LOSS_MAX:
            return f"{sum(self._recent)} of the last {len(self._recent)} replies missing or corrupt (last {what})"
        return None

    def _answered(self) -> None:
        self._missed = 0
        self._recent.append(False)

    def _fail(self, reason: str) -> DeviceFault:
        """Vent, record the fault, and build the exception to raise (saying whether the vent was
        acknowledged: a hung board may still hold pressure)."""
        acked = self.vent()
        self.state = "FAULT"
        self._event({"kind": "fault", "t": self._t(), "reason": reason, "vent_acknowledged": acked})
        return DeviceFault(f"{reason}; {vent_words(acked)}", file=self.port)

    # --- Backend ------------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port and handshake; checks the board against the arm. Does not arm."""
        if self._journal_path is not None and self._journal is None:
            try:
                self._journal = open(self._journal_path, "a", encoding="ascii")
            except OSError as err:
                raise MjsoftError(f"cannot write the frame journal: {err.strerror or err}",
                                  file=str(self._journal_path)) from None
        if self._ser is None:
            import serial
            try:
                self._ser = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=0.02,
                                                  write_timeout=1.0)
            except (serial.SerialException, ValueError, OSError) as err:
                raise MjsoftError(f"cannot open the serial port: {err}", file=self.port) from None
        try:
            self._ser.reset_input_buffer()
        except Exception:  # not every URL handler supports it
            pass
        self._buf = b""
        deadline = time.monotonic() + self.boot_timeout
        ident = None
        while ident is None and time.monotonic() < deadline:
            seq, sent, reply, raw, _ = self._exchange(P.HELLO, P.PROTOCOL_VERSION,
                                                      timeout=min(0.25, max(0.01, deadline - time.monotonic())))
            self._entry("hello", seq, sent, raw)
            ident = reply if isinstance(reply, P.Identity) else None
        if ident is None:
            raise MjsoftError(f"the board did not answer HELLO within {self.boot_timeout:g} s "
                              "(wrong port, wrong baud rate, or not mjsoft firmware)", file=self.port)
        self.identity = ident
        self._check_identity(ident)
        ack = self._heartbeat()
        self.state, self.fault = ack.state, ack.fault

    def _check_identity(self, ident: P.Identity) -> None:
        problems = []
        if ident.protocol != P.PROTOCOL_VERSION:
            problems.append(f"protocol version {ident.protocol}, host speaks {P.PROTOCOL_VERSION}")
        if ident.n_channels != self.n:
            problems.append(f"{ident.n_channels} channels, arm '{self.arm_params.name}' needs {self.n}")
        if abs(ident.p_max - self.pipeline.p_max) > 1.0:
            problems.append(f"ceiling {ident.p_max:.0f} Pa, arm '{self.arm_params.name}' has "
                            f"{self.pipeline.p_max:.0f} Pa")
        if problems:
            self._event({"kind": "refused", "t": self._t(), "reason": "; ".join(problems)})
            raise MjsoftError("refusing to arm: board " + "; ".join(problems)
                              + f" (firmware {ident.firmware})", file=self.port)

    def _heartbeat(self) -> P.Ack:
        try:
            seq, sent, reply, raw, boot = self._exchange(P.HB)
        except DeviceFault as err:
            raise self._fail(err.reason) from None
        self._entry("hb", seq, sent, raw)
        if boot and self._armed:
            raise self._fail("the board rebooted mid-run")
        if isinstance(reply, P.Nak):
            raise self._fail(f"the board refused a heartbeat: {reply.reason}")
        if not isinstance(reply, P.Ack):
            if reason := self._missing(f"HB seq {seq}"):
                raise self._fail(reason)
            return P.Ack(seq, self.state, self.fault, np.full(self.n, np.nan))
        self._answered()
        return reply

    def arm(self, clear_fault: bool = False) -> None:
        """Send ARM (after CLEAR when ``clear_fault`` and the board has a latched fault)."""
        if self.identity is None:
            raise DeviceFault("arm() before open()", file=self.port)
        if self._armed:
            return
        if self.fault != "NONE" and clear_fault:
            seq, sent, _, raw, _ = self._exchange(P.CLEAR)
            self._entry("clear", seq, sent, raw, cleared=self.fault)
        seq, sent, reply, raw, _ = self._exchange(P.ARM)
        self._entry("arm", seq, sent, raw)
        if isinstance(reply, P.Nak):
            hint = " (pass clear_fault / drive --clear-fault)" if reply.reason == "FAULT" else ""
            raise self._fail(f"the board refused ARM: {reply.reason}, latched fault {reply.fault}{hint}")
        if not isinstance(reply, P.Ack):
            raise self._fail("the board did not acknowledge ARM")
        if reply.state != "ARMED":
            raise self._fail(f"the board is {reply.state} after ARM")
        self.pipeline.reset()
        self._armed = True
        self._last_set = -math.inf
        self.state, self.fault = reply.state, reply.fault

    def command(self, lengths) -> Report:
        """Lengths (3N,), m -> one SET frame of guarded integer-Pa setpoints -> Report."""
        if not self._armed:
            raise DeviceFault("command() on a board that is not armed", file=self.port)
        stage = self.pipeline(lengths)           # raises InvalidCommand before anything is sent
        now = self.clock()
        slot = max(now, self._last_set + self.pipeline.dt)   # at most one SET per period of real time
        if slot > now:
            time.sleep(slot - now)
        elapsed = None if math.isinf(self._last_set) else slot - self._last_set
        self._last_set = slot
        try:
            seq, sent, reply, raw, boot = self._exchange(P.SET, *P.to_wire(stage.p_guarded))
        except DeviceFault as err:           # the link died (unplugged): vent what can be vented, say so
            raise self._fail(err.reason) from None
        missed = not isinstance(reply, (P.Ack, P.Nak))
        measured = np.full(self.n, np.nan)
        state = self.state
        fault_reason = None
        if boot:
            fault_reason = "the board rebooted mid-run (it is vented and disarmed)"
        elif missed:
            fault_reason = self._missing(f"SET seq {seq}")
        elif isinstance(reply, P.Nak):
            state = reply.state
            fault_reason = (f"the board refused SET seq {seq}: {reply.reason} "
                            f"(state {reply.state}, fault {reply.fault})")
        else:
            self._answered()
            state, self.fault, measured = reply.state, reply.fault, reply.p_measured
            limit = self.pipeline.p_max * (1.0 + self.over_tolerance)
            over = np.flatnonzero(measured > limit)
            if reply.state != "ARMED":
                fault_reason = f"the board is {reply.state} (fault {reply.fault}) while the host drives it"
            elif over.size:
                fault_reason = (f"measured pressure {measured[over[0]]:.0f} Pa on channel {over[0]} "
                                f"above the ceiling {self.pipeline.p_max:.0f} Pa")
        self.state = state
        report = Report(seq, self._t(), stage.q_command, stage.q_clipped, stage.p_target, stage.p_guarded,
                        measured, stage.flags(), state, missed)
        self._event(report_entry(report, sent=sent.decode("ascii").rstrip(), elapsed=elapsed,
                                 reply=None if raw is None else raw.decode("ascii", "replace").rstrip()))
        if fault_reason:
            raise self._fail(fault_reason)
        return report

    def read(self) -> Telemetry:
        """A heartbeat: measured pressures and the board's state."""
        if self.identity is None:
            raise DeviceFault("read() before open()", file=self.port)
        ack = self._heartbeat()
        if self._armed and ack.state != "ARMED" and np.all(np.isfinite(ack.p_measured)):
            raise self._fail(f"the board is {ack.state} (fault {ack.fault}) while the host drives it")
        return Telemetry(self._t(), ack.p_measured, self.pipeline.map.length(ack.p_measured), ack.state,
                         ack.fault)

    def vent(self) -> bool:
        """Send VENT (up to three tries). Never raises. The board honours VENT in every state.

        Returns True when the board acknowledged it (False: no port, or no answer); also kept in
        ``vent_acknowledged``.
        """
        self._armed = False
        self.pipeline.reset()
        acked = False
        for attempt in range(3 if self._ser is not None else 0):
            try:
                seq, sent, reply, raw, _ = self._exchange(P.VENT, timeout=self.ack_timeout)
                self._entry("vent", seq, sent, raw, attempt=attempt)
                if isinstance(reply, P.Ack):
                    self.state, self.fault = reply.state, reply.fault
                    acked = True
                    break
            except Exception as err:        # a dead port: log it and try again, never raise
                self._event({"kind": "vent-failed", "t": self._t(), "reason": f"{type(err).__name__}: {err}"})
        self.vent_acknowledged = acked
        return acked

    def close(self) -> None:
        if self._ser is not None and self._own_serial:
            try:
                self._ser.close()
            except Exception:
                pass
        self._ser = None
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if self.state != "FAULT":
            self.state = "CLOSED"

    def log(self) -> list[dict]:
        return list(self._log)


def vent_words(acked: bool | None) -> str:
    """How a message ends: whether the rig is known to be vented."""
    if acked:
        return "the rig has been vented (VENT acknowledged)"
    if acked is None:
        return "nothing was armed (no VENT needed)"
    return "VENT sent but NOT acknowledged: the board may still hold pressure, close the supply valve"
