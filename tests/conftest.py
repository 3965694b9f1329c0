"""Shared test fixtures. MUJOCO_GL must be set before mujoco is imported anywhere."""

import os
import pathlib

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = pathlib.Path(__file__).resolve().parent.parent
DATA_DIR = REPO / "tests" / "data"     # the modal kinematics test vectors (modal_vectors.json)
