"""Every fault of the fake board, over a real pty through pyserial; timing on a fake clock."""

import numpy as np
import pytest
import serial

from mjsoft.backends import protocol as P
from mjsoft.backends.base import DeviceFault
from mjsoft.backends.fake_device import FakeClock, FakeRegulatorBoard, Faults
from mjsoft.backends.pneumatic import PneumaticBackend
from mjsoft.errors import MjsoftError


def _vented_by_host(board):
    return board.state in ("VENTED", "FAULT") and not board.setpoints().any() and board.received(P.VENT)


def test_clean_run_tracks_the_setpoint_and_vents_on_exit(board, rig_on, q_mid):
    with rig_on(board) as rig:
        for _ in range(40):
            r = rig.command(q_mid)
        assert r.state == "ARMED" and not r.missed
        assert np.all(r.p_measured > 0) and np.all(r.p_measured <= r.p_guarded)
        assert board.state == "ARMED" and board.setpoints().max() == r.p_guarded.max()
    assert _vented_by_host(board) and board.core.vent_reason == "host"
    kinds = [e["kind"] for e in rig.log()]
    assert kinds[:3] == ["hello", "hb", "arm"] and kinds.count("set") == 40 and kinds[-1] == "vent"


def test_one_dropped_ack_is_tolerated_and_logged(board_factory, rig_on, q_mid):
    board = board_factory(faults=Faults(drop_ack=7))
    with rig_on(board, ack_timeout=0.05) as rig:
        reports = [rig.command(q_mid) for _ in range(20)]
    missed = [r for r in reports if r.missed]
    assert missed and all(np.isnan(r.p_measured).all() for r in missed)
    assert sum(e.get("missed", False) for e in rig.log()) == len(missed)


def test_all_acks_dropped_faults_and_vents(board, rig_on, q_mid):
    with rig_on(board, ack_timeout=0.05) as rig:
        rig.command(q_mid)
        board.faults.drop_ack = 1
        with pytest.raises(DeviceFault, match="no valid reply to 2 frames in a row"):
            for _ in range(5):
                rig.command(q_mid)
    assert _vented_by_host(board)      # the VENT frames still reach the board


def test_corrupt_crc_from_the_board(board, rig_on, q_mid):
    with rig_on(board, ack_timeout=0.05) as rig:
        board.faults.corrupt_crc = 5          # every 5th reply damaged: tolerated
        for _ in range(12):
            rig.command(q_mid)
        assert rig.corrupt_frames >= 2
        board.faults.corrupt_crc = 1          # all damaged: fault
        with pytest.raises(DeviceFault, match="corrupt"):
            for _ in range(5):
                rig.command(q_mid)
    assert _vented_by_host(board)
    assert any(e["kind"] == "corrupt" for e in rig.log())


def test_corrupt_board_cannot_even_handshake(board_factory, arm):
    board = board_factory(faults=Faults(corrupt_crc=1))
    with pytest.raises(MjsoftError, match="did not answer HELLO"):
        with PneumaticBackend(arm, board.port, ack_timeout=0.02, boot_timeout=0.2):
            pass
    assert not board.received(P.ARM) and not board.received(P.SET)


def test_silent_board_faults_the_host(board_factory, rig_on, q_mid):
    board = board_factory(faults=Faults(silence=10))
    with pytest.raises(DeviceFault, match="no valid reply") as err:
        with rig_on(board, ack_timeout=0.05) as rig:
            for _ in range(20):
                rig.command(q_mid)
    assert "VENT sent but NOT acknowledged" in str(err.value)     # a hung board: no false comfort
    vents = [e for e in rig.log() if e["kind"] == "vent"]
    assert len(vents) >= 3 and all(v["reply"] is None for v in vents)   # tried, unanswered


def test_reboot_mid_run_faults_the_host(board_factory, rig_on, q_mid):
    board = board_factory(faults=Faults(reboot=5))
    with pytest.raises(DeviceFault, match="rebooted mid-run"):
        with rig_on(board) as rig:
            for _ in range(10):
                rig.command(q_mid)
    assert board.state == "VENTED" and not board.setpoints().any()
    assert any(e["kind"] == "boot" for e in rig.log())


def test_overpressure_reading_faults_the_host(board_factory, rig_on, q_mid):
    board = board_factory(faults=Faults(overpressure=3))
    with pytest.raises(DeviceFault, match="above the ceiling"):
        with rig_on(board) as rig:
            for _ in range(10):
                rig.command(q_mid)
    assert _vented_by_host(board)


def _raw(board):
    return serial.serial_for_url(board.port, baudrate=P.BAUDRATE, timeout=0.5)


def _ask(ser, line):
    ser.write(line)
    return P.parse(ser.readline())


def test_board_refuses_over_limit_setpoint_and_latches(board, arm):
    with _raw(board) as ser:
        ser.reset_input_buffer()
        assert _ask(ser, P.encode(P.HELLO, 1, 1)).kind == P.ID
        assert _ask(ser, P.encode(P.ARM, 2)).args[0] == "ARMED"
        nak = P.parse_nak(_ask(ser, P.encode(P.SET, 3, *[int(arm.pressure_max) + 1] * 6)))
        assert (nak.reason, nak.state, nak.fault) == ("LIMIT", "FAULT", "LIMIT")
        assert not board.setpoints().any()
        assert P.parse_nak(_ask(ser, P.encode(P.ARM, 4))).reason == "FAULT"        # latched
        assert P.parse_ack(_ask(ser, P.encode(P.CLEAR, 5))).state == "VENTED"
        assert P.parse_ack(_ask(ser, P.encode(P.ARM, 6))).state == "ARMED"


def test_board_rules_arm_session_seq_and_vent(board):
    with _raw(board) as ser:
        ser.reset_input_buffer()
        assert P.parse_nak(_ask(ser, P.encode(P.ARM, 1))).reason == "NO_SESSION"
        _ask(ser, P.encode(P.HELLO, 10, 1))
        assert P.parse_nak(_ask(ser, P.encode(P.SET, 11, *[1000] * 6))).reason == "NOT_ARMED"
        assert P.parse_ack(_ask(ser, P.encode(P.SET, 12, *[0] * 6))).state == "VENTED"
        assert P.parse_nak(_ask(ser, P.encode(P.HB, 12))).reason == "SEQ"          # replay
        bad = P.encode(P.HB, 13).replace(b"*", b"*F")[:-2] + b"\n"
        assert P.parse_nak(_ask(ser, bad)).reason in ("CRC", "FORMAT")
        _ask(ser, P.encode(P.ARM, 14))
        _ask(ser, P.encode(P.SET, 15, *[5000] * 6))
        assert board.state == "ARMED"
        assert _ask(ser, b"VENT 0*0000\n").kind == P.ACK                         # bad CRC, still vents
        assert board.state == "VENTED" and not board.setpoints().any()


def test_watchdog_vents_and_latches_on_a_fake_clock(board_factory, rig_on, arm, q_mid):
    clock = FakeClock()
    board = board_factory(clock=clock)
    with rig_on(board) as rig:
        for _ in range(10):                     # frames every 0.1 s keep it alive
            rig.command(q_mid)
            clock.advance(0.1)
            board.wait_cycles()
        assert board.state == "ARMED"
        clock.advance(0.3)                      # host goes quiet past 250 ms
        board.wait_cycles()
        assert (board.state, board.fault) == ("FAULT", "WATCHDOG") and not board.setpoints().any()
        with pytest.raises(DeviceFault, match="WATCHDOG"):
            rig.command(q_mid)
    with pytest.raises(DeviceFault, match="latched fault WATCHDOG"):
        with rig_on(board):
            pass
    rig = PneumaticBackend(arm, board.port, ack_timeout=0.05, auto_arm=False)
    with rig:
        rig.arm(clear_fault=True)
        assert rig.command(q_mid).state == "ARMED"
    assert [e["kind"] for e in rig.log()][:4] == ["hello", "hb", "clear", "arm"]


def test_first_order_lag_on_a_fake_clock(board_factory, rig_on, arm):
    clock = FakeClock()
    board = board_factory(clock=clock, tau=0.05)
    with rig_on(board, slew_rate=5e6, dt=0.1) as rig:       # 500 kPa a frame: one step to the target
        p = rig.command(arm.q_max).p_guarded
        clock.advance(0.05)                     # one time constant
        board.wait_cycles()
        np.testing.assert_allclose(rig.read().p_measured, p * (1 - np.exp(-1)), atol=1.0)


def test_tcp_transport(arm, q_mid):
    board = FakeRegulatorBoard.on_tcp(n_channels=6, p_max=arm.pressure_max).start()
    try:
        assert board.port.startswith("socket://127.0.0.1:")
        with PneumaticBackend(arm, board.port, ack_timeout=0.08, boot_timeout=1.0) as rig:
            for _ in range(5):
                assert rig.command(q_mid).state == "ARMED"
        assert board.received(P.VENT)
    finally:
        board.stop()


def test_slow_replay_keeps_the_watchdog_fed_with_heartbeats(board_factory, rig_on, q_mid):
    from mjsoft.backends.replay import run_commands
    clock = FakeClock()
    board = board_factory(clock=clock)

    def sleep(dt):
        clock.advance(dt)
        board.wait_cycles()

    with rig_on(board) as rig:
        done = run_commands(rig, [q_mid] * 3, dt=0.5, clock=clock, sleep=sleep)   # 0.5 s > 250 ms watchdog
        assert done.sent == 3 and done.heartbeats == 2 * 6 and board.state == "ARMED"   # every 80 ms
    assert len(board.received(P.HB)) >= 2 * 6
    with pytest.raises(DeviceFault, match="WATCHDOG"):                # the same without heartbeats
        with rig_on(board, auto_arm=False) as rig:
            rig.arm(clear_fault=True)
            run_commands(rig, [q_mid] * 3, dt=0.5, clock=clock, sleep=sleep, heartbeat=1.0)
