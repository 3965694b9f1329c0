"""Driving the pneumatic rig's fake regulator board: ``mjsoft drive --dry-run`` runs the MFI policy of the
``prototype`` task through the safety pipeline onto a fake board on a pty (the real serial protocol,
pyserial), once cleanly and once with a board that goes silent mid-run; then reads both run records.

    python examples/fake_board.py [OUT_DIR]            # default: a new temporary folder

On a real rig: ``mjsoft drive --port /dev/ttyACM0 --task prototype`` (see docs/drive.md).
"""

import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

out = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else pathlib.Path(tempfile.mkdtemp(prefix="mjsoft_drive_"))
runs = {"clean": [], "silent board": ["--fault", "silence=20"]}   # the board stops answering after 20 frames
for name, extra in runs.items():
    folder = out / name.replace(" ", "_")
    cmd = [sys.executable, "-m", "mjsoft", "drive", "--dry-run", "--task", "prototype", "--steps", "50",
           "--quiet", "--out", str(folder), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    metrics = json.loads((folder / "metrics.json").read_text())
    log = np.load(folder / "log.npz")
    print(f"{name}: exit {proc.returncode}, status {metrics['status']}, {metrics['n_frames']} frames, "
          f"largest guarded pressure {metrics['p_guarded_max'] / 1000:.1f} kPa, largest step "
          f"{metrics['step_max']:.0f} Pa (limit {metrics['max_step']:.0f}), "
          f"{int(np.isnan(log['p_measured']).any(axis=1).sum())} frames without an acknowledgement")
    if metrics.get("fault"):
        print(f"  fault: {metrics['fault']}")
    if proc.returncode != (2 if extra else 0):         # 2: the fault ends the run, after venting
        sys.exit(f"unexpected exit {proc.returncode}: {proc.stderr.strip()}")
print(f"records in {out}")
