"""A fake pressure-regulator board: :class:`~mjsoft.backends.regulator.RegulatorCore` on a wire.

:class:`FakeRegulatorBoard` serves the core on a pty (``os.openpty()``; pyserial opens ``board.port``) or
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
from mjsoft.backends.regulator import FIRMWARE, RegulatorCore  # noqa: F401  (FIRMWARE: re-exported)
from mjsoft.errors import MjsoftError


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
    malformed: every K-th reply has a valid CRC but a malformed field (in turn: a ``nan`` pressure,
    ``1.5e3``, a double space, a short NAK, an ID without its ceiling).  lag: every reply leaves N ms late.
    silence: after N received frames the board hangs: reads nothing, answers nothing, holds pressure.
    reboot: after the N-th SET the board resets (vented, announces BOOT, session lost).
    overpressure: after the N-th SET channel 0 reads 50 % above the ceiling (regulator stuck).
    accept_over_limit: the board applies setpoints above its ceiling instead of faulting (a bug).
    """

    drop_ack: int = 0
    corrupt_crc: int = 0
    malformed: int = 0
    lag: int = 0
    silence: int = 0
    reboot: int = 0
    overpressure: int = 0
    accept_over_limit: bool = False

    NAMES = ("drop-ack", "corrupt-crc", "malformed", "lag", "silence", "reboot", "overpressure", "accept-over-limit")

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
                 vent_on_disconnect: bool = False, **core_kwargs):
        self.core = RegulatorCore(**core_kwargs)
        self.faults = faults or Faults()
        self.clock = clock
        self.poll = poll
        self.vent_on_disconnect = vent_on_disconnect
        self._pending: list[tuple[float, bytes]] = []    # lagged replies: (due, line)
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
        reboots the board, as opening a USB serial port resets an Arduino. A disconnect changes
        nothing, as a pulled USB cable does not (the watchdog vents an ARMED board), unless
        ``vent_on_disconnect=True``."""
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
        if f.malformed and self._tx % f.malformed == 0:
            line = _malform(line, self._tx // f.malformed)
        if f.lag:
            self._pending.append((time.monotonic() + f.lag / 1e3, line))
        else:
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
                with self.lock:            # no host: the watchdog still runs, as on a board with its cable out
                    self.core.tick(self.clock())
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
                if self.vent_on_disconnect:
                    with self.lock:
                        self.core._vent("disconnect")
                continue
            while chunk:      # a line is cut at MAX_LINE + 1 bytes: the core refuses it whole at its LF
                head, lf, chunk = chunk.partition(b"\n")
                buf = (buf + head)[: P.MAX_LINE + 1]
                if lf:
                    line, buf = buf + lf, b""
                    self._handle(line)
            while self._pending and self._pending[0][0] <= time.monotonic():
                self._write(self._pending.pop(0)[1])
            with self.lock:
                if not self._hung:
                    self.core.tick(self.clock())
            self.cycles += 1


def _malform(line: bytes, k: int) -> bytes:
    """A reply with a valid CRC and one field that breaks typed parsing (the k-th kind in turn)."""
    body = line.rstrip(b"\n").rpartition(b"*")[0]
    kind, seq, *args = body.split(b" ")
    variants = [[kind, seq, *args[:2], b"nan", *args[3:]], [kind, seq, *args[:2], b"1.5e3", *args[3:]],
                [kind, seq, b"", *args], [b"NAK", seq, b"FORMAT"], [b"ID", seq, b"mjsoft-fake-1.0", b"1", b"6"]]
    bad = b" ".join(variants[k % len(variants)])
    return bad + b"*%04X\n" % P.crc16(bad)
