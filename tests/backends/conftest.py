"""Fixtures for the backend tests: a fake regulator board on a real pty, the proto2 arm."""

import contextlib
import os
import pathlib
import shutil
import subprocess
import tty

import numpy as np
import pytest

from mjsoft import load_arm
from mjsoft.backends.fake_device import FakeRegulatorBoard
from mjsoft.backends.pneumatic import PneumaticBackend


@pytest.fixture(scope="session")
def arm():
    return load_arm("proto2")


@pytest.fixture
def board_factory(arm):
    """board_factory(**kwargs) -> a started FakeRegulatorBoard on a pty (stopped after the test)."""
    boards = []

    def make(**kwargs):
        kwargs.setdefault("n_channels", arm.n_chambers)
        kwargs.setdefault("p_max", arm.pressure_max)
        board = FakeRegulatorBoard.on_pty(**kwargs).start()
        boards.append(board)
        return board

    yield make
    for b in boards:
        b.stop()


@pytest.fixture
def board(board_factory):
    return board_factory()


@pytest.fixture
def rig_on(arm):
    """rig_on(board, **kwargs): a context manager giving an armed PneumaticBackend on the board's
    pty, with test-sized timeouts."""

    @contextlib.contextmanager
    def on(board, *, arm=arm, **kwargs):
        kwargs.setdefault("ack_timeout", 0.08)
        kwargs.setdefault("boot_timeout", 1.0)
        with PneumaticBackend(arm, board.port, **kwargs) as rig:
            yield rig

    return on


@pytest.fixture
def q_mid(arm):
    """A mid-range length command (3N,), m."""
    return np.asarray(arm.l_mid, dtype=float)


FIRMWARE = pathlib.Path(__file__).resolve().parents[2] / "firmware"


@pytest.fixture(scope="session")
def sim_board_exe(tmp_path_factory):
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    out = tmp_path_factory.mktemp("fw")
    subprocess.run(["sh", str(FIRMWARE / "build.sh"), "host"], check=True, env=dict(os.environ, OUT_DIR=str(out)),
                   capture_output=True, timeout=60)
    return out / "sim_board"


@pytest.fixture
def firmware_port(sim_board_exe):
    """start(n_channels, p_max) -> the pty path of a running host build of the firmware."""
    procs, fds = [], []

    def start(n_channels=6, p_max=300000):
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        procs.append(subprocess.Popen([str(sim_board_exe), str(n_channels), str(p_max)], stdin=master,
                                      stdout=master))
        fds.extend([master, slave])
        return os.ttyname(slave)

    yield start
    for p in procs:
        p.kill()
        p.wait(timeout=5)
    for fd in fds:
        os.close(fd)
