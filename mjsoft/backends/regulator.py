"""The board's logic in Python: the reference implementation of docs/protocol.md.

:class:`RegulatorCore` is the state machine (VENTED / ARMED / FAULT, sequence window, watchdog) with
a first-order pressure lag and the clock passed in; firmware/mjsoft_regulator/mjsoft_protocol.c is the
same machine in C. tests/backends/conformance.json is the table of line-in -> reply-out cases both
must answer alike; :mod:`mjsoft.backends.fake_device` serves this core on a pty or TCP.
"""

from __future__ import annotations

import numpy as np

from mjsoft.backends import protocol as P

FIRMWARE = "mjsoft-fake-1.0"


class RegulatorCore:
    """The firmware's state machine. Feed it lines with :meth:`handle`, time with :meth:`tick`.

    States: VENTED (boot state, setpoints 0, valves open to atmosphere), ARMED (setpoints applied),
    FAULT (vented, latched until CLEAR). See docs/protocol.md for every rule.

    Args:
        n_channels: regulators on the board.  p_max: hard ceiling, Pa (integer on the wire).
        watchdog: s without a valid frame before an ARMED board vents and latches WATCHDOG.
        tau: first-order time constant of each regulator, s.  protocol: version announced.
    """

    def __init__(self, *, n_channels: int = 6, p_max: float = 3.0e5, firmware: str = FIRMWARE,
                 protocol: int = P.PROTOCOL_VERSION, watchdog: float = P.WATCHDOG_S, tau: float = 0.05):
        self.ident = P.Identity(firmware, int(protocol), int(n_channels), float(int(p_max)))
        self.watchdog = float(watchdog)
        self.tau = float(tau)
        self.pressure = np.zeros(self.ident.n_channels)   # what the regulators hold, Pa
        self.reboot(None)

    # --- state -------------------------------------------------------------------------------
    def reboot(self, now) -> bytes:
        """Power-on reset: vented, no session, fault cleared. Returns the BOOT line."""
        self.state, self.fault = "VENTED", "NONE"
        self.setpoint = np.zeros(self.ident.n_channels)
        self.session = False
        self.last_seq = 0
        self.last_valid = now
        self.last_tick = now
        self.vent_reason = "boot"
        return P.encode_identity(P.BOOT, 0, self.ident)

    def _vent(self, reason: str, fault: str | None = None) -> None:
        self.setpoint[:] = 0.0
        self.vent_reason = reason
        if fault is not None:
            self.state, self.fault = "FAULT", fault
        elif self.state != "FAULT":
            self.state = "VENTED"

    def tick(self, now: float) -> None:
        """Advance the pressure lag to ``now`` and run the watchdog."""
        if self.last_tick is None:
            self.last_tick = now
        dt = max(0.0, now - self.last_tick)
        self.last_tick = now
        if self.last_valid is None:
            self.last_valid = now
        if self.state == "ARMED" and now - self.last_valid > self.watchdog:
            self._vent("watchdog", "WATCHDOG")
        # First-order regulator: dp/dt = (p_set - p)/tau, integrated exactly over dt.
        a = 1.0 - np.exp(-dt / self.tau) if self.tau > 0 else 1.0
        self.pressure += a * (self.setpoint - self.pressure)

    def measured(self) -> list[int]:
        return P.to_wire(np.maximum(self.pressure, 0.0))

    def _ack(self, seq: int) -> bytes:
        return P.encode(P.ACK, seq, self.state, self.fault, *self.measured())

    def _nak(self, seq: int, reason: str) -> bytes:
        return P.encode(P.NAK, seq, reason, self.state, self.fault)

    def handle(self, line: bytes, now: float, *, accept_over_limit: bool = False) -> bytes | None:
        """One received line (the bytes up to and including LF) -> the reply line, or None for an
        empty line. The order of the checks is docs/protocol.md's "Processing a line"."""
        self.tick(now)
        if line.rstrip(b"\n") in (b"", b"\r"):
            return None                                  # rule 1: an empty line is no frame
        if P.is_vent(line):                              # rule 2: VENT vents whatever else is wrong
            self._vent("host")
            try:
                seq = P.parse(line).seq
            except P.FrameError:
                seq = 0
            return self._ack(seq)
        try:
            f = P.parse(line)                            # rule 3: length, CRC, format
        except P.FrameError as err:
            return self._nak(0, err.reason)
        if f.kind == P.HELLO:                            # rule 4
            if len(f.args) != 1 or not f.args[0].isdigit():
                return self._nak(f.seq, "FORMAT")
            self._vent("hello")
            self.session = int(f.args[0]) == self.ident.protocol
            self.last_seq, self.last_valid = f.seq, now
            return P.encode_identity(P.ID, f.seq, self.ident)
        if f.kind not in P.HOST_TYPES:
            return self._nak(f.seq, "UNKNOWN")
        if not self.session:
            return self._nak(f.seq, "NO_SESSION")
        if not P.seq_newer(f.seq, self.last_seq):
            return self._nak(f.seq, "SEQ")
        want = self.ident.n_channels if f.kind == P.SET else 0
        if len(f.args) != want or not all(a.isdigit() for a in f.args):
            return self._nak(f.seq, "FORMAT")
        values = np.array([float(a) for a in f.args])
        if f.kind == P.SET and np.any(values > self.ident.p_max) and not accept_over_limit:
            self._vent("limit", "LIMIT")
            return self._nak(f.seq, "LIMIT")
        if self.state == "FAULT" and f.kind in (P.ARM, P.SET):
            return self._nak(f.seq, "FAULT")
        if f.kind == P.SET and self.state != "ARMED" and np.any(values > 0):
            return self._nak(f.seq, "NOT_ARMED")
        self.last_seq, self.last_valid = f.seq, now     # accepted: only now the window moves
        if f.kind == P.CLEAR and self.state == "FAULT":
            self.state, self.fault = "VENTED", "NONE"
        elif f.kind == P.ARM:
            self.state = "ARMED"
        elif f.kind == P.SET and self.state == "ARMED":
            self.setpoint = values
        return self._ack(f.seq)
