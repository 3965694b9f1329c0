"""A fake pressure-regulator board: the firmware side of protocol v1 in Python.

:class:`RegulatorCore` is the firmware's logic (state machine, watchdog, first-order pressure lag)
with the clock passed in; firmware/mjsoft_regulator/ implements the same machine in C.
:class:`FakeRegulatorBoard` serves it on a pty (``os.openpty()``; pyserial opens ``board.port``) or
on loopback TCP (``socket://127.0.0.1:PORT``) from a thread, with fault injection
(:class:`Faults`) and an injectable clock (:class:`FakeClock`) so watchdog tests need no sleeps.
"""

from __future__ import annotations

import dataclasses
import os
import select
import socket
import threading
import time
import tty

import numpy as np

from mjsoft.backends import protocol as P
from mjsoft.errors import MjsoftError

FIRMWARE = "mjsoft-fake-1.0"


class FakeClock:
    """A clock that only moves when told: ``clock()`` returns the time, ``advance(dt)`` moves it."""

    def __init__(self, start: float = 0.0):
        self._t = float(start)
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> None:
        with self._lock:
            self._t += float(dt)


@dataclasses.dataclass
class Faults:
    """What the board does wrong. Counts are of frames the board has received (N) or sent (K).

    drop_ack: drop every K-th reply (1: all of them).  corrupt_crc: every K-th reply has a bad CRC.
    silence: after N received frames the board hangs: reads nothing, answers nothing, holds pressure.
    reboot: after the N-th SET the board resets (vented, announces BOOT, session lost).
    overpressure: after the N-th SET channel 0 reads 50 % above the ceiling (regulator stuck).
    accept_over_limit: the board applies setpoints above its ceiling instead of faulting (a bug).
    """

    drop_ack: int = 0
    corrupt_crc: int = 0
    silence: int = 0
    reboot: int = 0
    overpressure: int = 0
    accept_over_limit: bool = False

    NAMES = ("drop-ack", "corrupt-crc", "silence", "reboot", "overpressure", "accept-over-limit")

    @classmethod
    def parse(cls, specs) -> Faults:
        """From CLI specs like ``["drop-ack=3", "reboot=10"]``."""
        f = cls()
        for spec in specs or ():
            name, _, value = spec.partition("=")
            if name not in cls.NAMES:
                raise MjsoftError(f"unknown fault {name!r} (one of {', '.join(cls.NAMES)})", key="--fault")
            attr = name.replace("-", "_")
            if name == "accept-over-limit":
                f.accept_over_limit = True
                continue
            try:
                n = int(value or 1)
            except ValueError:
                raise MjsoftError(f"fault {name} needs an integer count, got {value!r}", key="--fault") from None
            if n < 1:
                raise MjsoftError(f"fault {name} count must be >= 1, got {n}", key="--fault")
            setattr(f, attr, n)
        return f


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
        """One received line -> the reply line (or None for an empty line)."""
        self.tick(now)
        if not line.strip():
            return None
        if P.frame_type(line) == P.VENT:
            # VENT is honoured even with a bad checksum or sequence: venting is always safe.
            self._vent("host")
            try:
                seq = P.parse(line).seq
                self.last_valid = now
            except P.FrameError:
                seq = 0
            return self._ack(seq)
        try:
            f = P.parse(line)
        except P.FrameError as err:
            return self._nak(0, err.reason)
        if f.kind == P.HELLO:
            # A new session: whatever was going on, vent and disarm (a latched fault stays).
            self._vent("hello")
            self.session, self.last_seq, self.last_valid = True, f.seq, now
            return P.encode_identity(P.ID, f.seq, self.ident)
        if f.kind not in P.HOST_TYPES:
            return self._nak(f.seq, "UNKNOWN")
        if not self.session:
            return self._nak(f.seq, "NO_SESSION")
        if not P.seq_newer(f.seq, self.last_seq):
            return self._nak(f.seq, "SEQ")
        self.last_seq, self.last_valid = f.seq, now
        if f.kind == P.HB:
            return self._ack(f.seq)
        if f.kind == P.CLEAR:
            if self.state == "FAULT":
                self.state, self.fault = "VENTED", "NONE"
            return self._ack(f.seq)
        if f.kind == P.ARM:
            if self.state == "FAULT":
                return self._nak(f.seq, "FAULT")
            self.state = "ARMED"
            return self._ack(f.seq)
        # SET
        if len(f.args) != self.ident.n_channels or not all(a.isdigit() for a in f.args):
            return self._nak(f.seq, "FORMAT")
        values = P.from_wire(f.args)
        if np.any(values > self.ident.p_max) and not accept_over_limit:
            self._vent("limit", "LIMIT")
            return self._nak(f.seq, "LIMIT")
        if self.state == "FAULT":
            return self._nak(f.seq, "FAULT")
        if self.state != "ARMED":
            if np.any(values > 0):
                return self._nak(f.seq, "NOT_ARMED")
            return self._ack(f.seq)
        self.setpoint = values
        return self._ack(f.seq)


class FakeRegulatorBoard:
    """A :class:`RegulatorCore` served from a thread on a pty or a TCP socket, with faults.

    Example::

        with FakeRegulatorBoard.on_pty(n_channels=6, p_max=3e5) as board:
            with PneumaticBackend(arm, board.port) as rig:
                rig.command(q)

    Attributes: ``port`` (the URL pyserial opens), ``history`` (list of (t, "rx"|"tx", line)),
    ``core`` (the state machine; read it under ``board.lock``).
    """

    def __init__(self, *, faults: Faults | None = None, clock=time.monotonic, poll: float = 0.002,
                 **core_kwargs):
        self.core = RegulatorCore(**core_kwargs)
        self.faults = faults or Faults()
        self.clock = clock
        self.poll = poll
        self.lock = threading.Lock()
        self.history: list[tuple[float, str, bytes]] = []
        self.port: str | None = None
        self.cycles = 0
        self._rx = 0
        self._tx = 0
        self._sets = 0
        self._hung = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._fd: int | None = None
        self._slave: int | None = None
        self._server: socket.socket | None = None
        self._conn: socket.socket | None = None
        self.core.reboot(self.clock())

    # --- transports -----------------------------------------------------------------------------
    @classmethod
    def on_pty(cls, **kwargs) -> FakeRegulatorBoard:
        """A board on a fresh pseudo-terminal; ``board.port`` is the slave path for pyserial."""
        board = cls(**kwargs)
        master, slave = os.openpty()
        tty.setraw(slave)      # no echo, no line editing: a plain byte pipe like a USB CDC port
        tty.setraw(master)
        board._fd, board._slave = master, slave
        board.port = os.ttyname(slave)
        board._write(board.core.reboot(board.clock()))
        return board

    @classmethod
    def on_tcp(cls, host: str = "127.0.0.1", port: int = 0, **kwargs) -> FakeRegulatorBoard:
        """A board listening on TCP; ``board.port`` is ``socket://host:port``. Each new connection
        reboots the board, as opening a USB serial port resets an Arduino."""
        board = cls(**kwargs)
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((host, port))
        srv.listen(1)
        board._server = srv
        board.port = f"socket://{host}:{srv.getsockname()[1]}"
        return board

    def start(self) -> FakeRegulatorBoard:
        self._thread = threading.Thread(target=self._run, name="fake-regulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self._fd, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._fd = self._slave = None
        for s in (self._conn, self._server):
            if s is not None:
                s.close()
        self._conn = self._server = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False

    def serve_forever(self) -> None:
        """Run in the calling thread until stopped (the CLI)."""
        self._run()

    # --- views for tests --------------------------------------------------------------------------
    @property
    def state(self) -> str:
        with self.lock:
            return self.core.state

    @property
    def fault(self) -> str:
        with self.lock:
            return self.core.fault

    def setpoints(self) -> np.ndarray:
        with self.lock:
            return self.core.setpoint.copy()

    def pressures(self) -> np.ndarray:
        with self.lock:
            return self.core.pressure.copy()

    def received(self, kind: str | None = None) -> list[bytes]:
        """Lines the board received (optionally only those of one frame type)."""
        with self.lock:
            lines = [ln for _, d, ln in self.history if d == "rx"]
        return [ln for ln in lines if kind is None or P.frame_type(ln) == kind]

    def sent(self) -> list[bytes]:
        with self.lock:
            return [ln for _, d, ln in self.history if d == "tx"]

    def wait_cycles(self, n: int = 3, timeout: float = 2.0) -> None:
        """Block until the serving thread has run ``n`` more loop cycles (to see a clock advance)."""
        target = self.cycles + n
        deadline = time.monotonic() + timeout
        while self.cycles < target and time.monotonic() < deadline:
            time.sleep(self.poll)

    def reboot(self) -> None:
        """Reset the board now, as a brown-out would (announces BOOT)."""
        with self.lock:
            line = self.core.reboot(self.clock())
            self._rx = self._sets = 0
        self._write(line)

    # --- the loop ---------------------------------------------------------------------------------
    def _write(self, line: bytes) -> None:
        with self.lock:
            self.history.append((self.clock(), "tx", line))
        fd = self._fd if self._conn is None else self._conn.fileno()
        if fd is None:
            return
        try:
            os.write(fd, line)
        except OSError:
            pass

    def _reply(self, line: bytes | None) -> None:
        if line is None:
            return
        self._tx += 1
        f = self.faults
        if f.drop_ack and self._tx % f.drop_ack == 0:
            with self.lock:
                self.history.append((self.clock(), "drop", line))
            return
        if f.corrupt_crc and self._tx % f.corrupt_crc == 0:
            body, _, crc = line.rstrip(b"\n").rpartition(b"*")
            line = body + b"*%04X\n" % (int(crc, 16) ^ 0x5A5A)
        self._write(line)

    def _handle(self, line: bytes) -> None:
        now = self.clock()
        f = self.faults
        with self.lock:
            self.history.append((now, "rx", line))
            self._rx += 1
            if f.silence and self._rx > f.silence:
                self._hung = True
            if self._hung:
                return
            reply = self.core.handle(line, now, accept_over_limit=f.accept_over_limit)
            is_set = P.frame_type(line) == P.SET and reply is not None and reply.startswith(b"ACK")
            if is_set:
                self._sets += 1
            reboot = is_set and f.reboot and self._sets == f.reboot
            if is_set and f.overpressure and self._sets >= f.overpressure:
                self.core.pressure[0] = 1.5 * self.core.ident.p_max
                reply = self.core._ack(P.parse(line).seq)
        if reboot:
            self.reboot()    # the ACK is lost with the reset
            return
        self._reply(reply)

    def _accept(self) -> bool:
        try:
            ready, _, _ = select.select([self._server], [], [], self.poll)
        except (OSError, ValueError):
            return False
        if ready:
            self._conn, _ = self._server.accept()
            self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._write(self._boot())
        return bool(ready)

    def _boot(self) -> bytes:
        with self.lock:
            self._rx = self._sets = 0
            self._hung = False
            return self.core.reboot(self.clock())

    def _run(self) -> None:
        buf = b""
        while not self._stop.is_set():
            if self._server is not None and self._conn is None:
                self._accept()
                self.cycles += 1
                continue
            fd = self._fd if self._conn is None else self._conn.fileno()
            try:
                ready, _, _ = select.select([fd], [], [], self.poll)
                chunk = os.read(fd, 4096) if ready else b""
            except (OSError, ValueError):
                if self._stop.is_set():
                    break
                chunk = b""
                ready = []
            if ready and not chunk and self._conn is not None:     # TCP peer closed
                self._conn.close()
                self._conn = None
                buf = b""
                with self.lock:
                    self.core._vent("disconnect")
                continue
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._handle(line + b"\n")
            if len(buf) > P.MAX_LINE:
                buf = b""
            with self.lock:
                if not self._hung:
                    self.core.tick(self.clock())
            self.cycles += 1


def serve(*, tcp: str | None = None, faults=(), n_channels: int = 6,
          p_max: float = 3.0e5, protocol: int = P.PROTOCOL_VERSION, tau: float = 0.05,
          watchdog: float = P.WATCHDOG_S, out=print) -> int:
    """The ``mjsoft fake-device`` command: serve a board on a pty (or TCP ``host:port``) until Ctrl-C."""
    kw = dict(faults=Faults.parse(faults), n_channels=n_channels, p_max=p_max, protocol=protocol,
              tau=tau, watchdog=watchdog)
    if tcp:
        host, _, port = tcp.rpartition(":")
        try:
            if not port.isdigit() or not 0 <= int(port) < 65536:
                raise ValueError(f"port must be an integer in 0 .. 65535 (0: any free port), got {port!r}")
            board = FakeRegulatorBoard.on_tcp(host or "127.0.0.1", int(port), **kw)
        except (ValueError, OSError, OverflowError) as err:
            raise MjsoftError(f"cannot listen on {tcp}: {err}", key="--tcp") from None
    else:
        board = FakeRegulatorBoard.on_pty(**kw)
    out(board.port, flush=True)
    try:
        board.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        board.stop()
    return 0
