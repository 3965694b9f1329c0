"""Rig safety under faults (each row of the fault tables in docs/drive.md), on real ptys: pacing and
slew per real time, malformed replies, signals, kills, an unplugged port, over-long lines, TCP."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from mjsoft import cli
from mjsoft.backends import protocol as P
from mjsoft.backends.base import DeviceFault
from mjsoft.backends.fake_device import FakeRegulatorBoard, Faults, _malform
from mjsoft.backends.pipeline import check_timing
from mjsoft.backends.pneumatic import PneumaticBackend
from mjsoft.backends.replay import read_journal, run_commands
from mjsoft.errors import MjsoftError


def _sets(board):
    """(t, p) of every SET the board received, board clock."""
    with board.lock:
        rx = [(t, ln) for t, d, ln in board.history if d == "rx" and P.frame_type(ln) == P.SET]
    return [(t, P.from_wire(P.parse(ln).args)) for t, ln in rx]


def _gaps(board):
    with board.lock:
        t = [t for t, d, _ in board.history if d == "rx"]
    return np.diff(t)


@pytest.mark.parametrize("faults", [Faults(drop_ack=5), Faults(lag=30)], ids=["every 5th reply lost", "30 ms lag"])
def test_slew_holds_per_unit_of_real_time_and_late_frames_are_dropped(board_factory, arm, faults):
    board = board_factory(faults=faults)
    slew, dt = 1.0e6, 0.02
    rig = PneumaticBackend(arm, board.port, dt=dt, slew_rate=slew, boot_timeout=1.0)
    done = None
    try:
        with rig:
            t0 = time.monotonic()
            done = run_commands(rig, np.tile(arm.q_max, (40, 1)), dt=dt)       # every frame slew-limited
            took = time.monotonic() - t0
    except DeviceFault as err:         # a loaded machine may delay one more reply: a fault, rightly
        assert "replies missing" in str(err) or "in a row" in str(err)
    sets = _sets(board)
    if done is not None:
        assert done.sent == len(sets) and done.sent + done.dropped == 40
        assert took < 40 * dt + 0.1               # the stream kept to real time: nothing was caught up
        assert done.dropped > 0 or not faults.lag
    assert len(sets) >= 5
    for e in (e for e in rig.log() if e["kind"] == "set" and e["elapsed"] is not None):
        assert e["elapsed"] >= dt - 1e-9           # on the host's clock: SETs at least a period apart
    jitter = 0.008                                # the board's clock: its own poll, the pty, a busy machine
    for (ta, pa), (tb, pb) in zip(sets, sets[1:]):
        assert np.abs(pb - pa).max() <= slew * (tb - ta + jitter), (tb - ta, np.abs(pb - pa).max())
    assert _gaps(board).max() < P.HEARTBEAT_S     # a frame at least every 100 ms, waiting for replies included


def test_a_slow_stream_keeps_the_100_ms_promise(board_factory, arm):
    board = board_factory()
    with PneumaticBackend(arm, board.port, dt=0.05, boot_timeout=1.0) as rig:
        done = run_commands(rig, np.tile(arm.l_mid, (4, 1)), dt=0.3)      # periods beyond the watchdog
    assert done.sent == 4 and done.heartbeats >= 9 and board.fault == "NONE"
    assert _gaps(board).max() < P.HEARTBEAT_S


@pytest.mark.parametrize("k", range(5))
def test_each_malformed_reply_fails_typed_parsing(k):
    ack = P.encode(P.ACK, 7, "ARMED", "NONE", *[1000] * 6)
    f = P.parse(_malform(ack, k)) if k != 2 else None            # k = 2: a double space fails parse itself
    with pytest.raises(P.FrameError):
        f = f or P.parse(_malform(ack, k))
        {P.ACK: lambda: P.parse_ack(f, 6), P.NAK: lambda: P.parse_nak(f), P.ID: lambda: P.parse_identity(f)}[f.kind]()


@pytest.mark.parametrize("reply, words", [
    ("ACK 3 ARMED NONE 1 2 3 4 5 nan", "pressure"), ("ACK 3 ARMED NONE 1 2 3 4 5 1.5e3", "pressure"),
    ("ACK 3 ARMED NONE 1 2 3 4 5", "5 pressures"), ("ACK 3 ARMED NONE 1 2 3 4 5 -6", "pressure"),
    ("ACK 3 ARMED WATCH-DOG 0 0 0 0 0 0", "state/fault"), ("ACK 3 armed NONE 0 0 0 0 0 0", "state/fault"),
    ("NAK 3 LIMIT", "not a NAK"), ("NAK 3 LIMIT FAULT limit", "state/fault"), ("ID 3 fw 1 6", "identity"),
    ("ID 3 fw 1 6 3e5", "ceiling"), ("ID 3 fw x 6 300000", "protocol"),
])
def test_typed_parsing_is_strict(reply, words):
    body = reply.encode()
    f = P.parse(body + b"*%04X" % P.crc16(body))
    with pytest.raises(P.FrameError, match=words):
        {P.ACK: lambda: P.parse_ack(f, 6), P.NAK: lambda: P.parse_nak(f), P.ID: lambda: P.parse_identity(f)}[f.kind]()


def _drive(tmp_path, *extra):
    src = tmp_path / "q.npy"
    np.save(src, np.tile([0.004] * 6, (60, 1)))
    out = tmp_path / "rec"
    return cli.main(["drive", "--dry-run", "--replay", str(src), "--out", str(out), "--quiet", *extra]), out


def _record(out):
    metrics = json.loads((out / "metrics.json").read_text())
    journal = read_journal(out / "frames.jsonl")
    with np.load(out / "log.npz") as log:
        n = len(log["p_guarded"])
    return metrics, journal, n


def test_malformed_replies_are_tolerated_once_then_one_line_fault(tmp_path, capsys):
    rc, out = _drive(tmp_path, "--fault", "malformed=5")       # 2 in 10, every variant in turn: tolerated
    metrics, journal, n = _record(out)
    assert rc == 0 and metrics["status"] == "done" and metrics["frames_missed"] >= 5
    assert len([e for e in journal if e.get("kind") == "corrupt"]) >= 5
    capsys.readouterr()
    (tmp_path / "b").mkdir()
    rc, out = _drive(tmp_path / "b", "--fault", "malformed=2")
    err = capsys.readouterr().err.strip().splitlines()
    metrics, journal, n = _record(out)
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0] and "VENT" in err[0]
    assert metrics["status"] == "fault" and isinstance(metrics["vent_acknowledged"], bool)
    assert n == len([e for e in journal if e.get("tx", "").startswith("SET")])     # the last SET is there


def test_any_exception_is_a_vented_stop_with_a_record(tmp_path, capsys, monkeypatch):
    from mjsoft.backends import pneumatic
    real = pneumatic.PneumaticBackend.command
    calls = []

    def buggy(self, q):
        calls.append(1)
        if len(calls) == 5:
            raise ZeroDivisionError("a bug")
        return real(self, q)

    monkeypatch.setattr(pneumatic.PneumaticBackend, "command", buggy)
    rc, out = _drive(tmp_path)
    err = capsys.readouterr().err.strip().splitlines()
    metrics, journal, n = _record(out)
    assert rc == 1 and len(err) == 1 and "internal error: ZeroDivisionError" in err[0]
    assert "VENT acknowledged" in err[0] and metrics["status"] == "fault" and metrics["vent_acknowledged"] is True
    assert n == 4 and journal[-1]["kind"] == "vent"


def test_vent_never_raises_and_an_unplugged_board_is_one_line(board_factory, arm, q_mid):
    board = board_factory()
    rig = PneumaticBackend(arm, board.port, boot_timeout=1.0)
    with pytest.raises(DeviceFault) as err:
        with rig:
            rig.command(q_mid)
            board.stop()                              # the cable is pulled: the port reads EIO
            rig.command(q_mid)
    assert "NOT acknowledged" in str(err.value) and "\n" not in str(err.value)
    assert rig.vent() is False and rig.vent_acknowledged is False        # again, on a closed port: no raise


def _spawn(args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.Popen([sys.executable, "-m", "mjsoft.cli", *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _drive_child(tmp_path, board, frames=3000):
    src = tmp_path / "q.npy"
    np.save(src, np.tile([0.004] * 6, (frames, 1)))
    out = tmp_path / "rec"
    child = _spawn(["drive", "--port", board.port, "--yes", "--replay", str(src), "--out", str(out), "--dt", "0.02"])
    line = child.stderr.readline()
    assert line.startswith("frame 50:"), line + child.stderr.read()
    return child, out


def _finish(child):
    try:
        rc = child.wait(timeout=15)
        return rc, child.stderr.read().strip().splitlines()
    finally:
        if child.poll() is None:
            child.kill()


def _board_sets(board):
    return [ln.decode().rstrip() for ln in board.received(P.SET)]


@pytest.mark.parametrize("delay", [0.0, 0.011, 0.037])
def test_a_signal_while_waiting_for_a_reply_loses_no_frame(tmp_path, board_factory, delay):
    board = board_factory(faults=Faults(lag=30))              # the host spends most of its time waiting
    child, out = _drive_child(tmp_path, board)
    time.sleep(delay)
    child.send_signal(signal.SIGINT)
    rc, err = _finish(child)
    metrics, journal, n = _record(out)
    sent = [e["tx"] for e in journal if e.get("tx", "").startswith("SET")]
    assert rc == 130 and err[-1] == "mjsoft drive: stopped by SIGINT; the rig has been vented (VENT acknowledged)"
    assert sent == _board_sets(board) and n == len(sent)      # every SET that reached the board, in order
    assert metrics["status"] == "interrupted" and metrics["vent_acknowledged"] is True
    assert board.state == "VENTED" and board.core.vent_reason == "host"


def test_a_second_ctrl_c_cannot_cut_the_vent_or_the_record_short(tmp_path, board_factory):
    board = board_factory()
    child, out = _drive_child(tmp_path, board)
    with board.lock:
        board.faults.silence = board._rx               # the board hangs now: no VENT will be answered
    child.send_signal(signal.SIGINT)
    time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    rc, err = _finish(child)
    metrics, journal, n = _record(out)
    vents = [e for e in journal if e.get("tx", "").startswith("VENT")]
    assert rc == 130 and len(vents) == 3 and len([ln for ln in board.received(P.VENT)]) == 3
    assert "stopped by SIGINT" in err[-1] and "VENT sent but NOT acknowledged" in err[-1]
    assert metrics["vent_acknowledged"] is False and n == len(_board_sets(board))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_print_their_line(tmp_path, board_factory, sig):
    board = board_factory()
    child, out = _drive_child(tmp_path, board)
    child.send_signal(sig)
    rc, err = _finish(child)
    name = signal.Signals(sig).name
    assert rc == 128 + sig
    assert err[-1] == f"mjsoft drive: stopped by {name}; the rig has been vented (VENT acknowledged)"
    assert json.loads((out / "metrics.json").read_text())["signal"] == name


def test_sigkill_leaves_a_partial_record_and_the_watchdog_vents(tmp_path, board_factory):
    board = board_factory()
    child, out = _drive_child(tmp_path, board)
    child.kill()
    t_kill = time.monotonic()
    child.wait(timeout=5)
    while board.state == "ARMED" and time.monotonic() - t_kill < 2.0:
        time.sleep(0.002)
    latency = time.monotonic() - t_kill
    assert (board.state, board.fault) == ("FAULT", "WATCHDOG") and latency < P.WATCHDOG_S + 0.1
    assert json.loads((out / "metrics.json").read_text())["status"] == "partial"
    sent = [e["tx"] for e in read_journal(out / "frames.jsonl") if e.get("tx", "").startswith("SET")]
    on_wire = _board_sets(board)
    assert sent[: len(on_wire)] == on_wire and len(sent) - len(on_wire) <= 1     # journalled before sending


def test_timing_limits_keep_a_lost_reply_under_the_watchdog():
    check_timing(dt=0.1, slew_rate=1e6, ack_timeout=0.08)
    with pytest.raises(MjsoftError, match="watchdog"):
        check_timing(dt=0.1, slew_rate=1e6, ack_timeout=0.08, watchdog=0.2)
    for kwargs, key in [({"ack_timeout": 0.25}, "ack_timeout"), ({"slew_rate": 1e12}, "slew_rate"),
                        ({"dt": 0.5}, "dt"), ({"ack_timeout": float("nan")}, "ack_timeout")]:
        with pytest.raises(MjsoftError, match=key):
            check_timing(**{"dt": 0.02, "slew_rate": 1e6, "ack_timeout": 0.08, **kwargs})


def _ask_in_pieces(port, first, second):
    with serial.serial_for_url(port, baudrate=P.BAUDRATE, timeout=0.5) as ser:
        time.sleep(0.05)
        ser.reset_input_buffer()
        for line in (P.encode(P.HELLO, 1, 1), P.encode(P.ARM, 2)):
            ser.write(line)
            ser.readline()
        ser.write(first)
        ser.flush()
        time.sleep(0.05)
        ser.write(second)
        reply = ser.readline()
        ser.write(P.encode(P.HB, 4))
        return reply, P.parse_ack(P.parse(ser.readline()), 6)


def test_a_set_hidden_in_an_over_long_line_is_never_executed(board, firmware_port):
    for port in (board.port, firmware_port()):
        reply, ack = _ask_in_pieces(port, b"X" * 170, P.encode(P.SET, 3, *[5000] * 6))
        assert P.parse_nak(P.parse(reply)).reason == "FORMAT" and ack.state == "ARMED"
        assert not ack.p_measured.any()


@pytest.mark.parametrize("vent_on_disconnect", [False, True])
def test_tcp_board_keeps_the_usb_watchdog_behaviour(arm, q_mid, vent_on_disconnect):
    board = FakeRegulatorBoard.on_tcp(n_channels=6, p_max=arm.pressure_max,
                                      vent_on_disconnect=vent_on_disconnect).start()
    try:
        rig = PneumaticBackend(arm, board.port, boot_timeout=1.0)
        rig.open()
        rig.arm()
        rig.command(q_mid)
        rig._ser.close()                            # the host vanishes without a VENT
        t0 = time.monotonic()
        while board.state == "ARMED" and time.monotonic() - t0 < 1.0:
            time.sleep(0.005)
        assert board.core.vent_reason == ("disconnect" if vent_on_disconnect else "watchdog")
        assert board.fault == ("NONE" if vent_on_disconnect else "WATCHDOG") and not board.setpoints().any()
    finally:
        board.stop()
