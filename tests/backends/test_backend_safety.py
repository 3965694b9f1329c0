"""Host safety: refuse mismatched boards; vent on exception, SIGTERM and SIGINT."""

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from mjsoft.backends import protocol as P
from mjsoft.backends.base import DeviceFault
from mjsoft.errors import MjsoftError


@pytest.mark.parametrize("board_kwargs, words", [
    ({"protocol": 2}, "protocol version 2"),
    ({"n_channels": 9}, "9 channels"),
    ({"p_max": 250000}, "ceiling 250000 Pa"),
    ({"p_max": 400000}, "ceiling 400000 Pa"),
])
def test_host_refuses_to_arm_a_mismatched_board(board_factory, rig_on, board_kwargs, words):
    board = board_factory(**board_kwargs)
    with pytest.raises(MjsoftError, match=f"refusing to arm: board .*{words}"):
        with rig_on(board):
            pass
    assert not board.received(P.ARM) and not board.received(P.SET)
    assert board.state == "VENTED"


def test_host_refuses_when_the_arm_differs(board, rig_on, arm):
    other = dataclasses.replace(arm, actuation=dataclasses.replace(arm.actuation, pressure_max=2.0e5))
    with pytest.raises(MjsoftError, match="ceiling"):
        with rig_on(board, arm=other):
            pass
    assert not board.received(P.ARM)


def test_no_board_on_the_port_is_one_clear_error(arm):
    from mjsoft.backends.pneumatic import PneumaticBackend
    with pytest.raises(MjsoftError, match="cannot open the serial port"):
        with PneumaticBackend(arm, "/dev/nonexistent-mjsoft-port"):
            pass


def test_vent_on_exception(board, rig_on, q_mid):
    with pytest.raises(RuntimeError, match="boom"):
        with rig_on(board) as rig:
            rig.command(q_mid)
            assert board.setpoints().any()
            raise RuntimeError("boom")
    assert board.state == "VENTED" and not board.setpoints().any() and board.core.vent_reason == "host"


def test_invalid_command_sends_nothing_and_vents_on_exit(board, rig_on, q_mid):
    from mjsoft.backends.pipeline import InvalidCommand
    with pytest.raises(InvalidCommand):
        with rig_on(board) as rig:
            rig.command(q_mid)
            n_set = len(board.received(P.SET))
            rig.command(np.full(6, np.nan))
    assert len(board.received(P.SET)) == n_set and board.state == "VENTED"


def test_command_before_arming_is_refused(board, arm):
    from mjsoft.backends.pneumatic import PneumaticBackend
    rig = PneumaticBackend(arm, board.port, auto_arm=False, ack_timeout=0.05)
    with rig:
        with pytest.raises(DeviceFault, match="not armed"):
            rig.command(np.zeros(6))
    assert not board.received(P.SET) and not board.received(P.ARM)


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from mjsoft import load_arm
    from mjsoft.backends.pneumatic import PneumaticBackend
    arm = load_arm("proto2")
    with PneumaticBackend(arm, sys.argv[1], ack_timeout=0.08) as rig:
        for _ in range(3):
            rig.command(arm.l_mid)
        print("READY", flush=True)
        while True:
            rig.command(arm.l_mid)
            time.sleep(0.01)
""")


@pytest.mark.parametrize("sig, rc", [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, None)])
def test_vent_on_signal_in_a_subprocess(board, sig, rc):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    child = subprocess.Popen([sys.executable, "-c", CHILD, board.port], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, env=env, text=True)
    try:
        line = child.stdout.readline()
        assert line.strip() == "READY", child.stderr.read()
        time.sleep(0.05)
        assert board.state == "ARMED" and board.setpoints().any()
        child.send_signal(sig)
        code = child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
    if rc is not None:
        assert code == rc
    assert board.state == "VENTED" and not board.setpoints().any()
    assert board.core.vent_reason == "host"          # vented by the host's VENT, not the watchdog
    assert P.frame_type(board.received()[-1]) == P.VENT
