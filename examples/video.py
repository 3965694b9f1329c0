"""One episode to a record, then the record to a video and a still (offscreen OpenGL, ``MUJOCO_GL``).

    python examples/video.py [OUT_DIR] [SECONDS]       # default: a new temporary folder, 3 s
"""

import dataclasses
import pathlib
import sys
import tempfile

from mjsoft import episode, render, tasks

out = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else pathlib.Path(tempfile.mkdtemp(prefix="mjsoft_video_"))
seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0
if not render.gl_available():
    sys.exit("no OpenGL for offscreen rendering: install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL")

# The plane task, shortened; the kinematic plant (the paper's own simulation) is the fastest to run.
task = dataclasses.replace(tasks.load_task("plane"), duration=seconds)
metrics, record = episode.run_episode(task, "mfi", seed=0, plant="kinematic", out_dir=out)
print(episode.summary_line(metrics))
video = render.render_record(record, out / "plane_mfi.mp4", size=(320, 240), fps=10, progress=False)
png = render.still(record, out / "plane_mfi.png", size=(320, 240), camera="oblique")
print(f"record {record}\nvideo  {video}\nstill  {png}")
