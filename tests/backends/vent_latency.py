"""Vent latency per fault: from the fault's onset to the VENT reaching the board (or the board's own
watchdog vent), on real ptys with the fake board and the real host code. Prints one row per fault.

    python tests/backends/vent_latency.py [REPEATS]
"""

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from mjsoft import load_arm
from mjsoft.backends import protocol as P
from mjsoft.backends.base import DeviceFault
from mjsoft.backends.fake_device import FakeRegulatorBoard
from mjsoft.backends.pneumatic import PneumaticBackend
from mjsoft.backends.replay import run_commands

ARM = load_arm("proto2")


def _vented_at(board, after):
    """Board time of the first VENT received, or of a vent by the board itself, after ``after``."""
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        with board.lock:
            for t, d, line in board.history:
                if t >= after and d == "rx" and P.frame_type(line) == P.VENT:
                    return t
            if board.core.state != "ARMED" and board.core.vent_reason in ("watchdog", "limit"):
                return board.clock()
        time.sleep(0.001)
    return float("nan")


def in_process(inject):
    """A run at 50 Hz; ``inject(board, rig)`` at 0.5 s; the latency from then to the VENT."""
    board = FakeRegulatorBoard.on_pty(n_channels=6, p_max=ARM.pressure_max).start()
    t_fault = []

    def fault():
        time.sleep(0.5)
        t_fault.append(board.clock())
        inject(board, rig)

    rig = PneumaticBackend(ARM, board.port, boot_timeout=1.0)
    try:
        with rig:
            threading.Thread(target=fault, daemon=True).start()
            run_commands(rig, np.tile(ARM.l_mid, (100, 1)), dt=0.02)
    except DeviceFault:
        pass
    latency = _vented_at(board, t_fault[0]) - t_fault[0]
    board.stop()
    return latency


def child(sig):
    """``mjsoft drive`` in a child process on the board; ``sig`` at the 50th frame."""
    board = FakeRegulatorBoard.on_pty(n_channels=6, p_max=ARM.pressure_max).start()
    with tempfile.TemporaryDirectory() as tmp:
        np.save(f"{tmp}/q.npy", np.tile(ARM.l_mid, (3000, 1)))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        proc = subprocess.Popen([sys.executable, "-m", "mjsoft.cli", "drive", "--port", board.port, "--yes",
                                 "--replay", f"{tmp}/q.npy", "--out", f"{tmp}/rec"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        proc.stderr.readline()
        t = board.clock()
        proc.send_signal(sig)
        latency = _vented_at(board, t) - t
        if sig == signal.SIGSTOP:
            proc.kill()
        proc.wait(timeout=10)
    board.stop()
    return latency


def _set(**kw):
    def inject(board, rig):
        with board.lock:
            for k, v in kw.items():
                setattr(board.faults, k, v)
    return inject


def _hang(board, rig):
    with board.lock:
        board.faults.silence = board._rx


FAULTS = {
    "every reply lost (two in a row)": lambda: in_process(_set(drop_ack=1)),
    "every reply with a bad CRC": lambda: in_process(_set(corrupt_crc=1)),
    "every reply malformed (valid CRC)": lambda: in_process(_set(malformed=1)),
    "board hangs (VENT unanswered)": lambda: in_process(_hang),
    "board reboots": lambda: in_process(lambda b, r: b.reboot()),
    "measured pressure above the ceiling": lambda: in_process(_set(overpressure=1)),
    "SIGINT": lambda: child(signal.SIGINT),
    "SIGTERM": lambda: child(signal.SIGTERM),
    "SIGHUP": lambda: child(signal.SIGHUP),
    "SIGKILL (board watchdog)": lambda: child(signal.SIGKILL),
    "host hangs, SIGSTOP (board watchdog)": lambda: child(signal.SIGSTOP),
}


def main(repeats: int = 5) -> None:
    print(f"{'fault':40s} {'median ms':>10s} {'max ms':>8s}  (n = {repeats}, 50 Hz, ack timeout 80 ms)")
    for name, run in FAULTS.items():
        ms = np.array([run() for _ in range(repeats)]) * 1e3
        print(f"{name:40s} {np.median(ms):10.1f} {ms.max():8.1f}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
