"""Wire protocol v1 between the host and the pressure-regulator board. Pure functions, no I/O.

One frame is one ASCII line ``BODY*CCCC\\n``: ``BODY`` is ``TYPE SEQ ARG...`` separated by single
spaces, ``CCCC`` the CRC-16/CCITT-FALSE of the ``BODY`` bytes in four upper-case hex digits. Pressures
travel as integer pascals (device units live here only; the rest of mjsoft is SI floats).
The full specification, written for firmware authors, is docs/protocol.md; the reference firmware
is firmware/mjsoft_regulator/.
"""

from __future__ import annotations

import dataclasses

import numpy as np

PROTOCOL_VERSION = 1
BAUDRATE = 115200
MAX_LINE = 160            # bytes, terminator included; longer lines are rejected as FORMAT
SEQ_MOD = 65536
WATCHDOG_S = 0.25         # the board vents and latches WATCHDOG after this long without a valid frame
HEARTBEAT_S = 0.1         # the host sends some frame at least this often while armed

# Host -> device frame types.
HELLO, ARM, SET, HB, VENT, CLEAR = "HELLO", "ARM", "SET", "HB", "VENT", "CLEAR"
HOST_TYPES = (HELLO, ARM, SET, HB, VENT, CLEAR)
# Device -> host frame types.
BOOT, ID, ACK, NAK = "BOOT", "ID", "ACK", "NAK"
DEVICE_TYPES = (BOOT, ID, ACK, NAK)
# Device states and fault codes (ACK/NAK carry both).
STATES = ("VENTED", "ARMED", "FAULT")
FAULTS = ("NONE", "WATCHDOG", "LIMIT", "SENSOR")
NAK_REASONS = ("CRC", "FORMAT", "SEQ", "NO_SESSION", "NOT_ARMED", "LIMIT", "FAULT", "UNKNOWN")


class FrameError(ValueError):
    """A line that is not a valid frame (bad CRC, bad format). ``reason`` is a NAK reason."""

    def __init__(self, reason: str, detail: str):
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor.

    ``crc16(b"123456789") == 0x29B1`` (the standard check value).
    """
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@dataclasses.dataclass(frozen=True)
class Frame:
    """A parsed frame: type, sequence number and the remaining tokens (strings)."""

    kind: str
    seq: int
    args: tuple[str, ...] = ()


def encode(kind: str, seq: int, *args) -> bytes:
    """One frame as bytes, terminator included. ``args`` are formatted with ``str``."""
    body = " ".join([kind, str(int(seq) % SEQ_MOD), *(str(a) for a in args)]).encode("ascii")
    return body + b"*%04X\n" % crc16(body)


def parse(line: bytes | str) -> Frame:
    """Parse one line (terminator optional). Raises :class:`FrameError` (reason CRC or FORMAT)."""
    if isinstance(line, str):
        line = line.encode("ascii", "replace")
    line = line.rstrip(b"\r\n")
    if len(line) + 1 > MAX_LINE:
        raise FrameError("FORMAT", f"line longer than {MAX_LINE} bytes")
    body, star, crc = line.rpartition(b"*")
    if not star or len(crc) != 4:
        raise FrameError("FORMAT", f"no '*CCCC' checksum in {line[:40]!r}")
    if not all(c in b"0123456789ABCDEFabcdef" for c in crc):
        raise FrameError("FORMAT", f"checksum {crc!r} is not hex")
    want = int(crc, 16)
    if crc16(body) != want:
        raise FrameError("CRC", f"checksum mismatch in {line[:40]!r}")
    try:
        tokens = body.decode("ascii").split(" ")
    except UnicodeDecodeError:
        raise FrameError("FORMAT", "non-ASCII bytes") from None
    if len(tokens) < 2 or not tokens[1].isdigit() or int(tokens[1]) >= SEQ_MOD:
        raise FrameError("FORMAT", f"no sequence number in {body[:40]!r}")
    return Frame(tokens[0], int(tokens[1]), tuple(tokens[2:]))


def frame_type(line: bytes) -> str:
    """The first token of a line, checksum or not (the board honours VENT without checking it)."""
    return line.split(b" ", 1)[0].split(b"*", 1)[0].strip().decode("ascii", "replace")


def seq_newer(seq: int, last: int) -> bool:
    """True when ``seq`` is ahead of ``last`` in the modulo-65536 window (gaps allowed)."""
    return 0 < (seq - last) % SEQ_MOD < SEQ_MOD // 2


# --- units at the wire -------------------------------------------------------------------------
def to_wire(p) -> list[int]:
    """Pa floats -> integer Pa for a SET frame (already guarded: multiples of 1 Pa, >= 0)."""
    return [int(v) for v in np.rint(np.asarray(p, dtype=float))]


def from_wire(tokens) -> np.ndarray:
    """Integer-Pa tokens -> float Pa array."""
    return np.array([int(t) for t in tokens], dtype=float)


# --- typed device replies ------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Identity:
    """What the board announces (BOOT) or answers to HELLO (ID)."""

    firmware: str
    protocol: int
    n_channels: int
    p_max: float     # Pa, the board's hard ceiling


@dataclasses.dataclass(frozen=True)
class Ack:
    """ACK of a host frame: the board's state, latched fault and measured pressures (Pa)."""

    seq: int
    state: str
    fault: str
    p_measured: np.ndarray


@dataclasses.dataclass(frozen=True)
class Nak:
    seq: int
    reason: str
    state: str
    fault: str


def encode_identity(kind: str, seq: int, ident: Identity) -> bytes:
    return encode(kind, seq, ident.firmware, ident.protocol, ident.n_channels, int(ident.p_max))


def parse_identity(frame: Frame) -> Identity:
    """BOOT/ID arguments: ``FIRMWARE PROTO N_CHANNELS P_MAX_PA``."""
    if frame.kind not in (BOOT, ID) or len(frame.args) != 4:
        raise FrameError("FORMAT", f"not an identity frame: {frame}")
    fw, proto, nch, pmax = frame.args
    try:
        return Identity(fw, int(proto), int(nch), float(int(pmax)))
    except ValueError:
        raise FrameError("FORMAT", f"bad identity fields {frame.args}") from None


def parse_ack(frame: Frame) -> Ack:
    """ACK arguments: ``STATE FAULT P1 ... Pn`` (integer Pa)."""
    if frame.kind != ACK or len(frame.args) < 2:
        raise FrameError("FORMAT", f"not an ACK: {frame}")
    state, fault, *ps = frame.args
    try:
        return Ack(frame.seq, state, fault, from_wire(ps))
    except ValueError:
        raise FrameError("FORMAT", f"bad pressures in ACK {frame.args}") from None


def parse_nak(frame: Frame) -> Nak:
    """NAK arguments: ``REASON STATE FAULT``."""
    if frame.kind != NAK or len(frame.args) != 3:
        raise FrameError("FORMAT", f"not a NAK: {frame}")
    return Nak(frame.seq, *frame.args)
