"""Wire protocol v1: checksum, framing, sequence window, units."""

import numpy as np
import pytest

from mjsoft.backends import protocol as P


def test_crc16_ccitt_false_check_value():
    assert P.crc16(b"123456789") == 0x29B1
    assert P.crc16(b"") == 0xFFFF


def test_encode_parse_round_trip():
    line = P.encode(P.SET, 42, 0, 150000, 300000)
    assert line.endswith(b"\n") and line.count(b"*") == 1
    f = P.parse(line)
    assert (f.kind, f.seq, f.args) == ("SET", 42, ("0", "150000", "300000"))
    assert P.parse(line.rstrip(b"\n") + b"\r\n") == f


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b.replace(b"SET", b"SEX"), "CRC"),          # body changed, CRC not
    (lambda b: b[:-3] + b"00\n", "CRC"),                   # CRC changed
    (lambda b: b.replace(b"*", b"#"), "FORMAT"),           # no checksum
    (lambda b: b"x" * 200 + b"\n", "FORMAT"),              # too long
])
def test_damaged_frames_are_rejected(mutate, reason):
    with pytest.raises(P.FrameError) as err:
        P.parse(mutate(P.encode(P.SET, 7, 1, 2)))
    assert err.value.reason == reason


def test_sequence_window_allows_gaps_not_replays():
    assert P.seq_newer(5, 4) and P.seq_newer(9, 4) and P.seq_newer(0, 65535)
    assert not P.seq_newer(4, 4) and not P.seq_newer(3, 4)


def test_identity_and_ack_round_trip():
    ident = P.Identity("fw-1.2", 1, 6, 300000.0)
    assert P.parse_identity(P.parse(P.encode_identity(P.ID, 3, ident))) == ident
    ack = P.parse_ack(P.parse(P.encode(P.ACK, 9, "ARMED", "NONE", *P.to_wire([1.4, 2.6]))))
    assert ack.state == "ARMED" and np.array_equal(ack.p_measured, [1.0, 3.0])
