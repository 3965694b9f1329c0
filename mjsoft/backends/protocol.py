"""Wire protocol v1 between the host and the pressure-regulator board. Pure functions, no I/O.

One frame is one ASCII line ``BODY*CCCC\\n``: ``BODY`` is ``TYPE SEQ ARG...`` separated by single
spaces, ``CCCC`` the CRC-16/CCITT-FALSE of the ``BODY`` bytes in four upper-case hex digits. Pressures
travel as integer pascals (device units live here only; the rest of mjsoft is SI floats).
The full specification, written for firmware authors, is docs/protocol.md; the reference firmware
is firmware/mjsoft_regulator/. Replies are parsed into types strictly: a field that is not exactly
what the specification says (``nan``, ``1.5e3``, a double space, a missing value) is a FrameError.
"""

from __future__ import annotations

import binascii
import dataclasses
import re

import numpy as np

PROTOCOL_VERSION = 1
BAUDRATE = 115200
MAX_LINE = 160            # bytes of a line, CR and LF included; a longer line is refused (FORMAT)
SEQ_MOD = 65536
WATCHDOG_S = 0.25         # the board vents and latches WATCHDOG after this long without an accepted frame
HEARTBEAT_S = 0.1         # the host sends some frame at least this often while armed, waiting included
HOST_IDLE_S = 0.08        # so it sends a heartbeat after this long idle, and waits at most this for a reply
WATCHDOG_MARGIN_S = 0.04  # host scheduling slack: ack timeout + period + this must stay under the watchdog

# Host -> device frame types.
HELLO, ARM, SET, HB, VENT, CLEAR = "HELLO", "ARM", "SET", "HB", "VENT", "CLEAR"
HOST_TYPES = (HELLO, ARM, SET, HB, VENT, CLEAR)
# Device -> host frame types.
BOOT, ID, ACK, NAK = "BOOT", "ID", "ACK", "NAK"
DEVICE_TYPES = (BOOT, ID, ACK, NAK)
# Device states and fault codes (ACK/NAK carry both). A host accepts any upper-case fault word
# (new codes are a compatible addition), but only these states.
STATES = ("VENTED", "ARMED", "FAULT")
FAULTS = ("NONE", "WATCHDOG", "LIMIT", "SENSOR")
NAK_REASONS = ("CRC", "FORMAT", "SEQ", "NO_SESSION", "NOT_ARMED", "LIMIT", "FAULT", "UNKNOWN")

_UINT = re.compile(rb"[0-9]{1,10}")
_WORD = re.compile(rb"[A-Z][A-Z_]*")
_FIRMWARE = re.compile(rb"[!-~]{1,40}")    # printable ASCII, no space


class FrameError(ValueError):
    """A line that is not a valid frame (bad CRC, bad format). ``reason`` is a NAK reason."""

    def __init__(self, reason: str, detail: str):
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor.

    ``crc16(b"123456789") == 0x29B1`` (the standard check value).
    """
    return binascii.crc_hqx(data, 0xFFFF)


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


def line_length(line: bytes) -> int:
    """Bytes the line takes on the wire, CR and LF included (an LF is counted if missing)."""
    return len(line) + (0 if line.endswith(b"\n") else 1)


def is_vent(line: bytes) -> bool:
    """A line whose first token is VENT (checksum or not): the board vents on it, always."""
    return line[:4] == b"VENT" and line[4:5] in (b"", b" ", b"*", b"\r", b"\n")


def parse(line: bytes | str) -> Frame:
    """Parse one line (terminator optional). Raises :class:`FrameError` (reason CRC or FORMAT)."""
    if isinstance(line, str):
        line = line.encode("ascii", "replace")
    if line_length(line) > MAX_LINE:
        raise FrameError("FORMAT", f"line longer than {MAX_LINE} bytes")
    line = line[:-1] if line.endswith(b"\n") else line
    line = line[:-1] if line.endswith(b"\r") else line
    body, star, crc = line.rpartition(b"*")
    if not star or len(crc) != 4:
        raise FrameError("FORMAT", f"no '*CCCC' checksum in {line[:40]!r}")
    if not all(c in b"0123456789ABCDEFabcdef" for c in crc):
        raise FrameError("FORMAT", f"checksum {crc!r} is not hex")
    if crc16(body) != int(crc, 16):
        raise FrameError("CRC", f"checksum mismatch in {line[:40]!r}")
    tokens = body.split(b" ")
    if not all(t and all(32 < c < 127 for c in t) for t in tokens):
        raise FrameError("FORMAT", f"empty token or non-printable byte in {body[:40]!r}")
    if len(tokens) < 2 or not _WORD.fullmatch(tokens[0]) or not _UINT.fullmatch(tokens[1]) \
            or int(tokens[1]) >= SEQ_MOD:
        raise FrameError("FORMAT", f"no frame type and sequence number in {body[:40]!r}")
    return Frame(tokens[0].decode(), int(tokens[1]), tuple(t.decode() for t in tokens[2:]))


def frame_type(line: bytes) -> str:
    """The first token of a line, checksum or not."""
    return line.split(b" ", 1)[0].split(b"*", 1)[0].strip().decode("ascii", "replace")


def seq_newer(seq: int, last: int) -> bool:
    """True when ``seq`` is ahead of ``last`` in the modulo-65536 window (gaps allowed)."""
    return 0 < (seq - last) % SEQ_MOD < SEQ_MOD // 2


# --- units at the wire -------------------------------------------------------------------------
def to_wire(p) -> list[int]:
    """Pa floats -> integer Pa for a SET frame (already guarded: multiples of 1 Pa, >= 0)."""
    return [int(v) for v in np.rint(np.asarray(p, dtype=float))]


def uint(token: str, what: str = "value") -> int:
    """A decimal integer of 1 to 10 digits and nothing else, or FrameError FORMAT."""
    if not _UINT.fullmatch(token.encode("ascii", "replace")):
        raise FrameError("FORMAT", f"{what} {token!r} is not an unsigned decimal integer")
    return int(token)


def from_wire(tokens) -> np.ndarray:
    """Integer-Pa tokens -> float Pa array (FrameError for anything but plain digits)."""
    return np.array([uint(t, "pressure") for t in tokens], dtype=float)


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


def _state_fault(state: str, fault: str, frame: Frame) -> tuple[str, str]:
    if state not in STATES or not _WORD.fullmatch(fault.encode()):
        raise FrameError("FORMAT", f"bad state/fault {state!r} {fault!r} in {frame.kind} {frame.seq}")
    return state, fault


def parse_identity(frame: Frame) -> Identity:
    """BOOT/ID arguments: ``FIRMWARE PROTO N_CHANNELS P_MAX_PA``."""
    if frame.kind not in (BOOT, ID) or len(frame.args) != 4:
        raise FrameError("FORMAT", f"not an identity frame: {frame}")
    fw, proto, nch, pmax = frame.args
    if not _FIRMWARE.fullmatch(fw.encode()):
        raise FrameError("FORMAT", f"bad firmware name {fw!r}")
    ident = Identity(fw, uint(proto, "protocol"), uint(nch, "channel count"), float(uint(pmax, "ceiling")))
    if ident.n_channels < 1:
        raise FrameError("FORMAT", "an identity with no channels")
    return ident


def parse_ack(frame: Frame, n: int | None = None) -> Ack:
    """ACK arguments: ``STATE FAULT P1 ... Pn`` (integer Pa); ``n``: the channel count to expect."""
    if frame.kind != ACK or len(frame.args) < 2:
        raise FrameError("FORMAT", f"not an ACK: {frame}")
    state, fault = _state_fault(*frame.args[:2], frame)
    if n is not None and len(frame.args) - 2 != n:
        raise FrameError("FORMAT", f"ACK {frame.seq} carries {len(frame.args) - 2} pressures, expected {n}")
    return Ack(frame.seq, state, fault, from_wire(frame.args[2:]))


def parse_nak(frame: Frame) -> Nak:
    """NAK arguments: ``REASON STATE FAULT``."""
    if frame.kind != NAK or len(frame.args) != 3 or not _WORD.fullmatch(frame.args[0].encode()):
        raise FrameError("FORMAT", f"not a NAK: {frame}")
    return Nak(frame.seq, frame.args[0], *_state_fault(*frame.args[1:], frame))
