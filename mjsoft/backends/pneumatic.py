"""The pneumatic rig: six pressure regulators behind a board that speaks protocol v1 over serial.

The host side of docs/protocol.md: handshake (refuses a board whose protocol version, channel
count or ceiling differ from the arm's), explicit ARM, one SET per command through the shared
:class:`~mjsoft.backends.pipeline.CommandPipeline`, fault handling (missing or corrupt replies,
NAKs, a reboot, a disarmed board, measured pressure above the ceiling: vent, then raise
:class:`~mjsoft.backends.base.DeviceFault` in one line), and a log of every frame.

There is deliberately no background heartbeat thread: if the host program hangs, the board's
watchdog must vent the rig, and a live thread would hide the hang. Call :meth:`read` (a
heartbeat) during pauses longer than ``HEARTBEAT_S``; :func:`run_commands` paces commands.
"""

from __future__ import annotations

import time

import numpy as np

from mjsoft.backends import protocol as P
from mjsoft.backends.base import Backend, DeviceFault, Report, Telemetry, report_entry
from mjsoft.backends.pipeline import DEFAULT_DT, DEFAULT_SLEW_RATE, CommandPipeline
from mjsoft.errors import MjsoftError


class PneumaticBackend(Backend):
    """The real rig (or the fake board) on a serial URL.

    Args:
        arm: :class:`mjsoft.arm.Arm`; its chamber count must equal the board's channel count and
            its ``pressure_max`` the board's ceiling.
        port: pyserial URL: ``/dev/ttyACM0``, a pty path, ``socket://host:port``.
        pressure_map: ``"paper"`` | ``"calibrated"`` | a map object.
        dt: control period, s (sets the slew step).  slew_rate: Pa/s.
        ack_timeout: s to wait for each reply.  missed_acks_allowed: consecutive missing or
            corrupt replies tolerated before a fault (the frame is logged as missed).
        boot_timeout: s to wait for the board to answer HELLO (an Arduino resets on open).
        over_tolerance: measured pressure above ``ceiling·(1+tol)`` is a fault.
        auto_arm: ``with`` arms on entry (``False``: call :meth:`arm` after confirming).
        serial: an already open pyserial-like object instead of opening ``port`` (tests).
    """

    def __init__(self, arm, port: str, *, pressure_map="paper", dt: float = DEFAULT_DT,
                 slew_rate: float = DEFAULT_SLEW_RATE, ack_timeout: float = 0.1,
                 missed_acks_allowed: int = 1, boot_timeout: float = 3.0, over_tolerance: float = 0.1,
                 baudrate: int = P.BAUDRATE, auto_arm: bool = True, serial=None, clock=time.monotonic):
        self.arm_params = arm
        self.port = port
        if not (isinstance(ack_timeout, (int, float)) and 0 < ack_timeout <= P.WATCHDOG_S):
            # A NaN deadline never expires; one beyond the board's watchdog lets it vent unnoticed.
            raise MjsoftError(f"must lie in (0, {P.WATCHDOG_S:g}] s (the board's watchdog), got {ack_timeout}",
                              key="ack_timeout")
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
        self._ser = serial
        self._own_serial = serial is None
        self._buf = b""
        self._seq = 0
        self._missed = 0
        self._armed = False
        self._t0 = clock()
        self._log: list[dict] = []
        self.corrupt_frames = 0

    # --- link -------------------------------------------------------------------------------------
    def _t(self) -> float:
        return self.clock() - self._t0

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % P.SEQ_MOD
        if self._seq == 0:
            self._seq = 1
        return self._seq

    def _send(self, line: bytes) -> None:
        try:
            self._ser.write(line)
            self._ser.flush()
        except Exception as err:  # pyserial raises several types
            raise DeviceFault(f"cannot write to the board: {err}", file=self.port) from None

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
        return line + b"\n"

    def _exchange(self, kind: str, *args, timeout: float | None = None):
        """Send one frame; return (seq, sent line, reply Frame or None, raw reply, boot seen)."""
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
            except P.FrameError:
                self.corrupt_frames += 1
                self._log.append({"kind": "corrupt", "t": self._t(), "line": raw.decode("ascii", "replace")})
                continue
            if f.kind == P.BOOT:
                boot = True
                self._log.append({"kind": "boot", "t": self._t(), "line": raw.decode("ascii")})
                continue
            if f.seq == seq and f.kind in (P.ACK, P.NAK, P.ID):
                return seq, line, f, raw, boot
            # a stale reply to an earlier frame: skip it

    def _entry(self, kind, seq, sent, raw, **extra) -> dict:
        entry = {"kind": kind, "seq": seq, "t": self._t(), "sent": sent.decode("ascii").rstrip(),
                 "reply": None if raw is None else raw.decode("ascii", "replace").rstrip()}
        entry.update(extra)
        self._log.append(entry)
        return entry

    def _fail(self, reason: str) -> DeviceFault:
        """Vent, record the fault, and build the exception to raise (saying whether the vent was
        acknowledged: a hung board may still hold pressure)."""
        acked = self.vent()
        self.state = "FAULT"
        self._log.append({"kind": "fault", "t": self._t(), "reason": reason, "vent_acknowledged": acked})
        if acked:
            return DeviceFault(f"{reason}; the rig has been vented", file=self.port)
        return DeviceFault(f"{reason}; VENT sent but NOT acknowledged: the board may still hold pressure, "
                           "close the supply valve", file=self.port)

    # --- Backend ------------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port and handshake; checks the board against the arm. Does not arm."""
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
            seq, sent, f, raw, _ = self._exchange(P.HELLO, P.PROTOCOL_VERSION,
                                                  timeout=min(0.25, max(0.01, deadline - time.monotonic())))
            self._entry("hello", seq, sent, raw)
            if f is not None and f.kind == P.ID:
                ident = P.parse_identity(f)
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
            self._log.append({"kind": "refused", "t": self._t(), "reason": "; ".join(problems)})
            raise MjsoftError("refusing to arm: board " + "; ".join(problems)
                              + f" (firmware {ident.firmware})", file=self.port)

    def _heartbeat(self) -> P.Ack:
        seq, sent, f, raw, boot = self._exchange(P.HB)
        self._entry("hb", seq, sent, raw)
        if boot and self._armed:
            raise self._fail("the board rebooted mid-run")
        if f is None:
            self._missed += 1
            if self._missed > self.missed_allowed:
                raise self._fail(f"no reply from the board to {self._missed} frames in a row "
                                 f"(timeout {self.ack_timeout:g} s)")
            return P.Ack(seq, self.state, self.fault, np.full(self.n, np.nan))
        if f.kind == P.NAK:
            raise self._fail(f"the board refused a heartbeat: {P.parse_nak(f).reason}")
        self._missed = 0
        return P.parse_ack(f)

    def arm(self, clear_fault: bool = False) -> None:
        """Send ARM (after CLEAR when ``clear_fault`` and the board has a latched fault)."""
        if self.identity is None:
            raise DeviceFault("arm() before open()", file=self.port)
        if self._armed:
            return
        if self.fault != "NONE" and clear_fault:
            seq, sent, f, raw, _ = self._exchange(P.CLEAR)
            self._entry("clear", seq, sent, raw, cleared=self.fault)
        seq, sent, f, raw, _ = self._exchange(P.ARM)
        self._entry("arm", seq, sent, raw)
        if f is None:
            raise self._fail("the board did not acknowledge ARM")
        if f.kind == P.NAK:
            nak = P.parse_nak(f)
            hint = " (pass clear_fault / drive --clear-fault)" if nak.reason == "FAULT" else ""
            raise self._fail(f"the board refused ARM: {nak.reason}, latched fault {nak.fault}{hint}")
        ack = P.parse_ack(f)
        if ack.state != "ARMED":
            raise self._fail(f"the board is {ack.state} after ARM")
        self.pipeline.reset()
        self._armed = True
        self.state, self.fault = ack.state, ack.fault

    def command(self, lengths) -> Report:
        """Lengths (3N,), m -> one SET frame of guarded integer-Pa setpoints -> Report."""
        if not self._armed:
            raise DeviceFault("command() on a board that is not armed", file=self.port)
        stage = self.pipeline(lengths)        # raises InvalidCommand before anything is sent
        seq, sent, f, raw, boot = self._exchange(P.SET, *P.to_wire(stage.p_guarded))
        missed = f is None
        measured = np.full(self.n, np.nan)
        state = self.state
        fault_reason = None
        if boot:
            fault_reason = "the board rebooted mid-run (it is vented and disarmed)"
        elif f is None:
            self._missed += 1
            if self._missed > self.missed_allowed:
                fault_reason = (f"no valid acknowledgement for {self._missed} frames in a row "
                                f"(last SET seq {seq}, timeout {self.ack_timeout:g} s, "
                                f"{self.corrupt_frames} corrupt frames so far)")
        elif f.kind == P.NAK:
            nak = P.parse_nak(f)
            state = nak.state
            fault_reason = f"the board refused SET seq {seq}: {nak.reason} (state {nak.state}, fault {nak.fault})"
        else:
            ack = P.parse_ack(f)
            self._missed = 0
            state, self.fault = ack.state, ack.fault
            if ack.p_measured.shape == (self.n,):
                measured = ack.p_measured
            if ack.state != "ARMED":
                fault_reason = f"the board is {ack.state} (fault {ack.fault}) while the host drives it"
            elif ack.p_measured.shape != (self.n,):
                fault_reason = f"ACK carries {ack.p_measured.size} pressures, expected {self.n}"
            else:
                limit = self.pipeline.p_max * (1.0 + self.over_tolerance)
                over = np.flatnonzero(measured > limit)
                if over.size:
                    fault_reason = (f"measured pressure {measured[over[0]]:.0f} Pa on channel {over[0]} "
                                    f"above the ceiling {self.pipeline.p_max:.0f} Pa")
        self.state = state
        report = Report(seq, self._t(), stage.q_command, stage.q_clipped, stage.p_target, stage.p_guarded,
                        measured, stage.flags(), state, missed)
        self._log.append(report_entry(report, sent=sent.decode("ascii").rstrip(),
                                      reply=None if raw is None else raw.decode("ascii", "replace").rstrip()))
        if fault_reason:
            raise self._fail(fault_reason)
        return report

    def read(self) -> Telemetry:
        """A heartbeat: measured pressures and the board's state."""
        if self.identity is None:
            raise DeviceFault("read() before open()", file=self.port)
        ack = self._heartbeat()
        if self._armed and ack.state not in ("ARMED",) and np.all(np.isfinite(ack.p_measured)):
            raise self._fail(f"the board is {ack.state} (fault {ack.fault}) while the host drives it")
        return Telemetry(self._t(), ack.p_measured, self.pipeline.map.length(ack.p_measured), ack.state,
                         ack.fault)

    def vent(self) -> bool:
        """Send VENT (up to three tries); never raises. The board honours VENT in every state.

        Returns True when the board acknowledged it (False: no port, or no answer).
        """
        self._armed = False
        self.pipeline.reset()
        if self._ser is None:
            return False
        for attempt in range(3):
            try:
                seq, sent, f, raw, _ = self._exchange(P.VENT, timeout=min(self.ack_timeout, 0.1))
            except DeviceFault as err:
                self._log.append({"kind": "vent-failed", "t": self._t(), "reason": str(err)})
                return False
            self._entry("vent", seq, sent, raw, attempt=attempt)
            if f is not None and f.kind == P.ACK:
                ack = P.parse_ack(f)
                self.state, self.fault = ack.state, ack.fault
                return True
        return False

    def close(self) -> None:
        if self._ser is not None and self._own_serial:
            try:
                self._ser.close()
            except Exception:
                pass
        self._ser = None
        if self.state != "FAULT":
            self.state = "CLOSED"

    def log(self) -> list[dict]:
        return list(self._log)

