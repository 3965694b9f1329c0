"""The per-control-step log of a run: its fields (dtype, shape, unit), :class:`StepLog` that accumulates
it, and :func:`check_log` that validates it (layout and units: renders/README.md)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mjsoft.errors import MjsoftError

# Per-step status codes in log["status"] (int8).
RUNNING, REACHED, TIMEOUT, COLLISION, DIVERGED = 0, 1, 2, 3, 4
STATUS_NAMES = {RUNNING: "running", REACHED: "reached", TIMEOUT: "timeout",
                COLLISION: "collision", DIVERGED: "diverged"}

# The log arrays the episode runner fills, one row per control step: name -> (dtype, trailing shape).
# Trailing-shape symbols: n actuator variables (chamber lengths), M body active points, nq MuJoCo qpos size.
# float32 (7 significant digits: below a micrometre on these metre-scale values) except the time axis.
LOG_FIELDS: dict[str, tuple[type, tuple[str | int, ...]]] = {
    "time": (np.float64, ()),                   # s since the episode start
    "q_command": (np.float32, ("n",)),          # commanded chamber length changes, m
    "q_measured": (np.float32, ("n",)),         # measured (simulated) chamber length changes, m
    "tip_command": (np.float32, (3,)),          # tip position of q_command by the kinematics, m, world
    "tip_measured": (np.float32, (3,)),         # tip position measured in the simulation, m, world
    "sensed_points": (np.float32, ("S", 3)),    # closest obstacle points, [tip, active points...], m
    "sensed_valid": (np.bool_, ("S",)),         # whether each closest point was sensed (within r_l2)
    "action": (np.float32, ("n",)),             # the policy's action (chamber length rates), m/s
    "status": (np.int8, ()),                    # STATUS_NAMES codes
    "qpos": (np.float32, ("nq",)),              # full MuJoCo qpos, to re-render without re-simulating
}
# Optional per-step arrays the renderer uses when present.
OPTIONAL_FIELDS: dict[str, tuple[type, tuple[str | int, ...]]] = {
    "sensed_from": (np.float32, ("S", 3)),      # the arm-side point each closest point is measured from, m
    "mocap_pos": (np.float32, ("nmocap", 3)),   # moving obstacles' positions (mocap bodies, model order), m
}
# Per-episode (not per-step) arrays.
STATIC_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "goal": (np.float64, (3,)),                 # goal position, m, world
}


class StepLog:
    """Accumulates one row per control step; :meth:`arrays` stacks them into the log.

    The first :meth:`append` fixes the field names and row shapes; every later row must match, so a
    shape mistake in the runner fails at the step where it happens, not when the record is loaded.
    Per-episode arrays (``goal``) are set once with :meth:`set_static`.
    """

    def __init__(self):
        self._rows: list[dict[str, np.ndarray]] = []
        self._static: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        """Forget all rows and static arrays."""
        self.__init__()

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, **arrays) -> None:
        """Add one control step, e.g. ``append(time=t, q_command=q, ..., qpos=physics.data.qpos)``.

        Values are copied (as the field's dtype). Raises ValueError on fields or shapes that differ from
        the first step's.
        """
        row = {k: np.array(v, dtype=_FIELD_DTYPES.get(k), copy=True) for k, v in arrays.items()}
        if self._rows:
            first = self._rows[0]
            bad = sorted(first.keys() ^ row.keys()) or [k for k in row if row[k].shape != first[k].shape]
            if bad:
                raise ValueError(f"step {len(self)}: {bad} missing, extra or shaped unlike the first step "
                                 f"({ {k: first[k].shape for k in bad if k in first} })")
        self._rows.append(row)

    def amend_last(self, **arrays) -> None:
        """Replace fields of the last step, e.g. ``amend_last(status=TIMEOUT)`` once the episode's end is known."""
        if not self._rows or arrays.keys() - self._rows[-1].keys():
            raise ValueError(f"no last step with the fields {sorted(arrays)} to amend")
        last = self._rows.pop()
        self.append(**{**last, **arrays})

    def set_static(self, **arrays) -> None:
        """Set per-episode arrays, e.g. ``set_static(goal=scene.goal)``."""
        self._static.update({k: np.array(v, dtype=_FIELD_DTYPES.get(k), copy=True) for k, v in arrays.items()})

    def arrays(self) -> dict[str, np.ndarray]:
        """The log so far: each per-step field stacked to shape (T, ...), plus the static arrays."""
        rows = self._rows
        return {**({k: np.stack([r[k] for r in rows]) for k in rows[0]} if rows else {}), **self._static}


_FIELD_DTYPES = {k: v[0] for k, v in {**LOG_FIELDS, **OPTIONAL_FIELDS, **STATIC_FIELDS}.items()}


def empty_log() -> dict[str, np.ndarray]:
    """A log of zero steps (unknown sizes 0, goal NaN), for a run stopped before its first step."""
    out = {name: np.zeros((0,) + tuple(d if isinstance(d, int) else 0 for d in trailing), dtype=dtype)
           for name, (dtype, trailing) in LOG_FIELDS.items()}
    out["goal"] = np.full(3, np.nan)
    return out


def check_log(log: Mapping[str, np.ndarray], *, file: str | None = None) -> None:
    """Check the names, ranks and the shared step count T of a log; raise MjsoftError naming the array."""
    missing = [k for k in (*LOG_FIELDS, *STATIC_FIELDS) if k not in log]
    if missing:
        raise MjsoftError(f"log lacks arrays {missing}", file=file)
    T = log["time"].shape[0] if log["time"].ndim == 1 else -1
    sizes: dict[str, int] = {}
    for name, (_, trailing) in {**LOG_FIELDS, **OPTIONAL_FIELDS}.items():
        if name not in log:
            continue
        a = log[name]
        if a.ndim != 1 + len(trailing) or a.shape[0] != T:
            want = "(" + ", ".join(["T", *map(str, trailing)]) + ")"
            raise MjsoftError(f"shape {a.shape}, expected {want} with T = {T}", file=file, key=name)
        for sym, size in zip(trailing, a.shape[1:], strict=True):
            if isinstance(sym, int) and size != sym or sizes.setdefault(str(sym), size) != size:
                raise MjsoftError(f"shape {a.shape} disagrees with the other arrays on {sym}",
                                  file=file, key=name)
    if log["goal"].shape != (3,):
        raise MjsoftError(f"shape {log['goal'].shape}, expected (3,)", file=file, key="goal")
