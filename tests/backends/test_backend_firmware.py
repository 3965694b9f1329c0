"""The reference firmware's protocol core (firmware/), built for the host, against the real host code.

The same checks as against the Python fake board: handshake, arm, commands, vent, refusals,
over-limit latch, watchdog. The AVR build of the whole sketch runs when avr-gcc and Debian's
arduino-core-avr are installed.
"""

import os
import pathlib
import shutil
import subprocess
import time

import numpy as np
import pytest
import serial

from mjsoft.backends import protocol as P
from mjsoft.backends.base import DeviceFault
from mjsoft.backends.pneumatic import PneumaticBackend
from mjsoft.errors import MjsoftError

FIRMWARE = pathlib.Path(__file__).resolve().parents[2] / "firmware"


def test_firmware_core_runs_the_host_pipeline(firmware_port, arm):
    port = firmware_port()
    with PneumaticBackend(arm, port, ack_timeout=0.08, boot_timeout=2.0) as rig:
        assert rig.identity == P.Identity("mjsoft-host-1.0", 1, 6, 300000.0)
        for _ in range(30):
            r = rig.command(arm.q_max)
            time.sleep(0.002)
        assert r.state == "ARMED" and np.all(r.p_measured > 0)
        assert np.all(r.p_guarded <= arm.pressure_max)
    vents = [e for e in rig.log() if e["kind"] == "vent"]
    assert vents and P.parse_ack(P.parse(vents[-1]["reply"])).state == "VENTED"


@pytest.mark.parametrize("kwargs, words", [({"n_channels": 4}, "4 channels"), ({"p_max": 200000}, "ceiling")])
def test_firmware_mismatch_is_refused(firmware_port, arm, kwargs, words):
    with pytest.raises(MjsoftError, match=f"refusing to arm.*{words}"):
        with PneumaticBackend(arm, firmware_port(**kwargs), ack_timeout=0.08, boot_timeout=2.0):
            pass


def test_firmware_limit_latch_session_and_vent_rules(firmware_port):
    with serial.serial_for_url(firmware_port(), baudrate=P.BAUDRATE, timeout=0.5) as ser:
        time.sleep(0.05)
        ser.reset_input_buffer()

        def ask(line):
            ser.write(line)
            return P.parse(ser.readline())

        assert P.parse_nak(ask(P.encode(P.ARM, 1))).reason == "NO_SESSION"
        assert ask(P.encode(P.HELLO, 5, 1)).kind == P.ID
        assert P.parse_nak(ask(P.encode(P.SET, 6, *[1000] * 6))).reason == "NOT_ARMED"
        assert P.parse_ack(ask(P.encode(P.HB, 6))).state == "VENTED"      # a refused frame keeps its seq free
        assert P.parse_nak(ask(P.encode(P.HB, 6))).reason == "SEQ"
        assert P.parse_nak(ask(b"HB 7*0000\n")).reason == "CRC"
        assert P.parse_ack(ask(P.encode(P.ARM, 8))).state == "ARMED"
        assert P.parse_ack(ask(P.encode(P.SET, 9, *[5000] * 6))).state == "ARMED"
        assert P.parse_ack(ask(b"VENT 10*0000\n")).state == "VENTED"          # bad CRC, still vents
        ask(P.encode(P.ARM, 11))
        nak = P.parse_nak(ask(P.encode(P.SET, 12, *[300001] * 6)))
        assert (nak.reason, nak.state, nak.fault) == ("LIMIT", "FAULT", "LIMIT")
        assert P.parse_nak(ask(P.encode(P.ARM, 13))).reason == "FAULT"
        assert P.parse_ack(ask(P.encode(P.CLEAR, 14))).state == "VENTED"


def test_firmware_watchdog(firmware_port, arm):
    with PneumaticBackend(arm, firmware_port(), ack_timeout=0.08, boot_timeout=2.0) as rig:
        rig.command(arm.l_mid)
        time.sleep(0.35)                            # the host goes quiet past 250 ms
        with pytest.raises(DeviceFault, match="WATCHDOG"):
            rig.command(arm.l_mid)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("avr-gcc") is None
                    or not pathlib.Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir(),
                    reason="avr-gcc / arduino-core-avr not installed")
def test_sketch_builds_for_arduino_uno(tmp_path):
    res = subprocess.run(["sh", str(FIRMWARE / "build.sh"), "avr"], env=dict(os.environ, OUT_DIR=str(tmp_path)),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "mjsoft_regulator.hex").stat().st_size > 1000
