"""One table of line-in -> reply-out cases (conformance.json, protocol v1 revision 2), run against the
Python board (RegulatorCore) and the C core of the firmware built for the host (line_check)."""

import json
import os
import pathlib
import re
import shutil
import subprocess

import pytest

from mjsoft.backends import protocol as P
from mjsoft.backends.regulator import RegulatorCore

HERE = pathlib.Path(__file__).resolve().parent
TABLE = json.loads((HERE / "conformance.json").read_text())
FIRMWARE = HERE.parents[1] / "firmware"


def expand(text: str) -> bytes:
    """The table's shorthand: {z:N} zeros, {x:N} letters x, *{crc} the CRC of what precedes it."""
    text = re.sub(r"\{([zx]):(\d+)\}", lambda m: ("0" if m.group(1) == "z" else "x") * int(m.group(2)), text)
    while "*{crc}" in text:
        head, tail = text.split("*{crc}", 1)
        text = f"{head}*{P.crc16(head.rsplit(chr(10), 1)[-1].encode()):04X}{tail}"
    return text.encode()


def python_board(steps):
    b = TABLE["board"]
    core = RegulatorCore(n_channels=b["n_channels"], p_max=b["p_max"], firmware=b["firmware"], tau=0.0)
    core.reboot(0.0)
    return [core.handle(expand(line) + b"\n", t / 1000.0) for t, line, _ in steps]


@pytest.fixture(scope="module")
def line_check(tmp_path_factory):
    if shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("no C compiler")
    out = tmp_path_factory.mktemp("fw")
    subprocess.run(["sh", str(FIRMWARE / "build.sh"), "host"], check=True, env=dict(os.environ, OUT_DIR=str(out)),
                   capture_output=True, timeout=60)
    b = TABLE["board"]

    def run(steps):
        feed = b"".join(b"%d %d\n" % (t, len(expand(line))) + expand(line) for t, line, _ in steps)
        res = subprocess.run([str(out / "line_check"), str(b["n_channels"]), str(b["p_max"]), b["firmware"]],
                             input=feed, capture_output=True, timeout=10, check=True)
        replies = res.stdout.split(b"=\n")[1:-1]        # the first chunk is BOOT
        assert len(replies) == len(steps), res.stdout
        return [r or None for r in replies]

    return run


def _want(steps):
    return [None if out is None else expand(out) + b"\n" for _, _, out in steps]


@pytest.mark.parametrize("case", list(TABLE["cases"]))
def test_python_board_conforms(case):
    steps = TABLE["cases"][case]
    for step, got, want in zip(steps, python_board(steps), _want(steps), strict=True):
        assert got == want, f"{case}: {step[1]!r}"


@pytest.mark.parametrize("case", list(TABLE["cases"]))
def test_c_core_conforms(case, line_check):
    steps = TABLE["cases"][case]
    for step, got, want in zip(steps, line_check(steps), _want(steps), strict=True):
        assert got == want, f"{case}: {step[1]!r}"


def test_the_table_covers_every_reason_and_state():
    text = json.dumps(TABLE)
    for word in (*P.NAK_REASONS, *P.STATES, "WATCHDOG", "LIMIT"):
        assert word in text, word
