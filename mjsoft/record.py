"""Run records: one folder per run, written atomically, loaded and validated.

A record folder holds (layout and array shapes: renders/README.md)::

    task.toml      the task as resolved (arm, scene, plant), re-loadable with mjsoft.tasks.load_task
    params.json    the run's parameters (controller, seed, time limit, command line ...)
    versions.json  mjsoft, MuJoCo, dm_control, numpy and Python versions
    log.npz        the per-control-step log (LOG_FIELDS)
    metrics.json   the run's summary; always has "status"
    *.mp4, *.png   any media

Atomicity: :class:`RecordWriter` writes into a hidden temporary sibling folder, every file itself to a
temporary name then ``os.replace``; on success the folder is renamed to its final name. An exception or
Ctrl-C inside the ``with`` block leaves ``<name>.partial`` holding what was logged, with
``metrics.json`` status "interrupted". A killed process (SIGKILL, power cut) can only leave the hidden
``.<name>.tmp-<pid>-*`` folder, never a final-named folder with a corrupt file; the next record written
to the same folder removes such leftovers of processes that no longer run.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import pathlib
import platform
import re
import shutil
import tempfile
import zipfile
from collections.abc import Mapping

import numpy as np

from mjsoft.errors import MjsoftError

# Per-step status codes in log["status"] (int8).
RUNNING, REACHED, TIMEOUT, COLLISION, DIVERGED = 0, 1, 2, 3, 4
STATUS_NAMES = {RUNNING: "running", REACHED: "reached", TIMEOUT: "timeout",
                COLLISION: "collision", DIVERGED: "diverged"}

# The log arrays the episode runner fills, one row per control step: name -> (dtype, trailing shape).
# Trailing-shape symbols: n actuator variables (chamber lengths), M body active points, nq MuJoCo qpos size.
LOG_FIELDS: dict[str, tuple[type, tuple[str | int, ...]]] = {
    "time": (np.float64, ()),                   # s since the episode start
    "q_command": (np.float64, ("n",)),          # commanded chamber length changes, m
    "q_measured": (np.float64, ("n",)),         # measured (simulated) chamber length changes, m
    "tip_command": (np.float64, (3,)),          # tip position of q_command by the kinematics, m, world
    "tip_measured": (np.float64, (3,)),         # tip position measured in the simulation, m, world
    "sensed_points": (np.float64, ("S", 3)),    # closest obstacle points, [tip, active points...], m
    "sensed_valid": (np.bool_, ("S",)),         # whether each closest point was sensed (within r_l2)
    "action": (np.float64, ("n",)),             # the policy's action (chamber length rates), m/s
    "status": (np.int8, ()),                    # STATUS_NAMES codes
    "qpos": (np.float64, ("nq",)),              # full MuJoCo qpos, to re-render without re-simulating
}
# Optional per-step arrays the renderer uses when present.
OPTIONAL_FIELDS: dict[str, tuple[type, tuple[str | int, ...]]] = {
    "sensed_from": (np.float64, ("S", 3)),      # the arm-side point each closest point is measured from, m
}
# Per-episode (not per-step) arrays.
STATIC_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "goal": (np.float64, (3,)),                 # goal position, m, world
}
REQUIRED_FILES = ("task.toml", "params.json", "versions.json", "log.npz", "metrics.json")
PARTIAL_SUFFIX = ".partial"


def versions() -> dict[str, str]:
    """Versions of mjsoft and what it runs on, for ``versions.json``."""
    import mujoco

    import mjsoft

    out = {"mjsoft": mjsoft.__version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
           "python": platform.python_version(), "platform": platform.platform()}
    try:
        import dm_control
        out["dm_control"] = getattr(dm_control, "__version__", "unknown")
    except ImportError:  # dm_control is only needed by the dynamic plant
        pass
    return out


class StepLog:
    """Accumulates one row per control step; :meth:`arrays` stacks them into the log.

    The first :meth:`append` fixes the field names and row shapes; every later row must match, so a
    shape mistake in the runner fails at the step where it happens, not when the record is loaded.
    Per-episode arrays (``goal``) are set once with :meth:`set_static`.
    """

    def __init__(self):
        self._rows: dict[str, list[np.ndarray]] = {}
        self._shapes: dict[str, tuple[int, ...]] = {}
        self._static: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        """Forget all rows and static arrays."""
        self.__init__()

    def __len__(self) -> int:
        return len(next(iter(self._rows.values()))) if self._rows else 0

    def append(self, **arrays) -> None:
        """Add one control step, e.g. ``append(time=t, q_command=q, ..., qpos=physics.data.qpos)``.

        Values are copied. Raises ValueError on a field or shape that differs from the first step.
        """
        rows = {}
        for name, value in arrays.items():
            dtype = _FIELD_DTYPES.get(name)
            rows[name] = np.array(value, dtype=dtype, copy=True)
        if not self._rows:
            self._shapes = {k: v.shape for k, v in rows.items()}
            self._rows = {k: [] for k in rows}
        if rows.keys() != self._rows.keys():
            missing = sorted(set(self._rows) - set(rows))
            extra = sorted(set(rows) - set(self._rows))
            raise ValueError(f"step {len(self)}: fields differ from the first step "
                             f"(missing {missing}, extra {extra})")
        for name, row in rows.items():
            if row.shape != self._shapes[name]:
                raise ValueError(f"step {len(self)}: '{name}' has shape {row.shape}, "
                                 f"first step had {self._shapes[name]}")
        for name, row in rows.items():
            self._rows[name].append(row)

    def amend_last(self, **arrays) -> None:
        """Replace fields of the last step, e.g. ``amend_last(status=TIMEOUT)`` once the episode's end is known."""
        if not self._rows:
            raise ValueError("no step to amend")
        for name, value in arrays.items():
            if name not in self._rows:
                raise ValueError(f"no field '{name}' in the log")
            row = np.array(value, dtype=_FIELD_DTYPES.get(name), copy=True)
            if row.shape != self._shapes[name]:
                raise ValueError(f"'{name}' has shape {row.shape}, the log's rows have {self._shapes[name]}")
            self._rows[name][-1] = row

    def set_static(self, **arrays) -> None:
        """Set per-episode arrays, e.g. ``set_static(goal=scene.goal)``."""
        for name, value in arrays.items():
            self._static[name] = np.array(value, dtype=_FIELD_DTYPES.get(name), copy=True)

    def arrays(self) -> dict[str, np.ndarray]:
        """The log so far: each per-step field stacked to shape (T, ...), plus the static arrays."""
        out = {name: (np.stack(rows) if rows else np.zeros((0,) + self._shapes[name]))
               for name, rows in self._rows.items()}
        out.update(self._static)
        return out


_FIELD_DTYPES = {k: v[0] for k, v in {**LOG_FIELDS, **OPTIONAL_FIELDS, **STATIC_FIELDS}.items()}


# ---------------------------------------------------------------------------------------------- writing

def _atomic_write_bytes(path: pathlib.Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, pathlib.Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def check_output_file(path: str | os.PathLike, key: str, suffixes: tuple[str, ...] | None = None) -> pathlib.Path:
    """Check, before any work, that a file can be written at ``path`` (its folder may not exist yet).

    Raises a one-line MjsoftError naming ``key`` for a wrong suffix, a folder at ``path``, a file
    where a folder of the path should be, or a folder that cannot take a new file.
    """
    path = pathlib.Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise MjsoftError(f"must end in {' or '.join(suffixes)}, got {str(path)!r}", key=key)
    if path.is_dir():
        raise MjsoftError(f"{str(path)!r} is a folder, not a file name", key=key)
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise MjsoftError(f"cannot write {str(path)!r}: {str(parent)!r} is a file, not a folder", key=key)
    try:   # the one sure test: make and remove a file there (root ignores permission bits)
        fd, probe = tempfile.mkstemp(prefix=".mjsoft-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise MjsoftError(f"cannot write into {str(parent)!r} ({err.strerror})", key=key) from None
    return path


def write_json(path: str | os.PathLike, obj) -> pathlib.Path:
    """Write ``obj`` as indented JSON, atomically (temporary name, then rename)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=2, sort_keys=False, default=_json_default, allow_nan=True)
    _atomic_write_bytes(path, (text + "\n").encode())
    return path


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> pathlib.Path:
    """Write arrays into a compressed ``.npz``, atomically."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **{k: np.asarray(v) for k, v in arrays.items()})
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def default_name(task_name: str = "run", policy: str | None = None) -> str:
    """A record folder name: ``<UTC time>_<task>[_<policy>]``, safe for file systems."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S")
    parts = [stamp, task_name] + ([policy] if policy else [])
    return re.sub(r"[^A-Za-z0-9._-]+", "-", "_".join(parts))


class RecordWriter:
    """Writes one run record atomically. Use as a context manager::

        with RecordWriter("renders", default_name("planar", "mfi")) as rec:
            rec.write_task(task)                  # a Task (its .to_toml()) or TOML text
            rec.write_params({"policy": "mfi", "seed": 0})
            rec.log.set_static(goal=scene.goal)
            for ...:
                rec.log.append(time=t, ..., qpos=data.qpos)
            rec.write_metrics({"status": "reached", ...})
        rec.path                                  # the final folder

    ``versions.json`` is written on entry. On leaving the block the log (``rec.log`` unless
    :meth:`write_log` was called) is written and the folder renamed to ``out_dir/name``. On an
    exception (KeyboardInterrupt included) it is renamed to ``out_dir/name.partial`` instead, with
    ``metrics.json`` status "interrupted" (and whatever metrics were written before, under
    "metrics_before_interrupt"), and the exception propagates. A name already taken gets ``-2``, ``-3`` ...

    Attributes:
        log: the :class:`StepLog` to append control steps to.
        path: the working folder inside the block; the final folder after it.
        partial: True after an interrupted block.
    """

    def __init__(self, out_dir: str | os.PathLike = "renders", name: str | None = None):
        self.out_dir = pathlib.Path(out_dir)
        self.name = name or default_name()
        if not self.name or "/" in self.name or self.name.startswith("."):
            raise MjsoftError(f"invalid record name {self.name!r}", file=str(self.out_dir))
        self.log = StepLog()
        self.path: pathlib.Path | None = None
        self.partial = False
        self._metrics: dict | None = None
        self._log_written = False
        self._tmp: pathlib.Path | None = None

    # -- context manager
    def __enter__(self) -> RecordWriter:
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            remove_stale_temporaries(self.out_dir)
            self._tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{self.name}.tmp-{os.getpid()}-",
                                                      dir=self.out_dir))
        except OSError as err:
            raise MjsoftError(f"cannot create the record folder: {err.strerror or err}",
                              file=str(self.out_dir)) from err
        self.path = self._tmp
        write_json(self._tmp / "versions.json", versions())
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        assert self._tmp is not None
        if exc_type is None:
            try:
                self._finish(partial=False)
            except BaseException as err:
                if self._tmp is not None:  # keep it as a partial record, not a stray temp folder
                    self._finish(partial=True, reason=f"{type(err).__name__}: {err}")
                raise
            return False
        try:
            self._finish(partial=True, reason=f"{exc_type.__name__}: {exc}" if str(exc) else exc_type.__name__)
        except Exception:  # never mask the original exception; keep the temp folder for inspection
            pass
        return False

    def _finish(self, *, partial: bool, reason: str | None = None) -> None:
        tmp = self._tmp
        for name, default in (("task.toml", None), ("params.json", {})):
            if not (tmp / name).exists():
                if name == "task.toml":
                    _atomic_write_bytes(tmp / name, b"# task not written before the run stopped\n")
                else:
                    write_json(tmp / name, default)
        if not self._log_written:
            arrays = self.log.arrays()
            if partial:  # stopped before the first step: empty arrays keep the record loadable
                arrays = {**empty_log(), **arrays}
            else:
                check_log(arrays, file="log")  # a runner bug: fail here, not when the record is loaded
            self.write_log(arrays)
        if partial:
            metrics = {"status": "interrupted", "reason": reason, "steps": len(self.log)}
            if self._metrics is not None:
                metrics["metrics_before_interrupt"] = self._metrics
            write_json(tmp / "metrics.json", metrics)
        elif self._metrics is None:
            write_json(tmp / "metrics.json", {"status": "complete", "steps": len(self.log)})
        final = self._free_name(self.name + (PARTIAL_SUFFIX if partial else ""))
        os.replace(tmp, final)
        self.path, self.partial, self._tmp = final, partial, None

    def _free_name(self, name: str) -> pathlib.Path:
        candidate, k = self.out_dir / name, 2
        while candidate.exists():
            stem, suffix = (name[: -len(PARTIAL_SUFFIX)], PARTIAL_SUFFIX) if name.endswith(PARTIAL_SUFFIX) \
                else (name, "")
            candidate, k = self.out_dir / f"{stem}-{k}{suffix}", k + 1
        return candidate

    # -- files
    def _require_open(self) -> pathlib.Path:
        if self._tmp is None:
            raise RuntimeError("RecordWriter is not open: use it as a context manager")
        return self._tmp

    def write_task(self, task) -> pathlib.Path:
        """Write ``task.toml`` from a Task (its ``to_toml()``) or from TOML text."""
        text = task if isinstance(task, str) else task.to_toml()
        path = self._require_open() / "task.toml"
        _atomic_write_bytes(path, text.encode())
        return path

    def write_params(self, params: Mapping) -> pathlib.Path:
        """Write ``params.json`` (numpy scalars/arrays, paths and dataclasses are converted)."""
        return write_json(self._require_open() / "params.json", dict(params))

    def write_metrics(self, metrics: Mapping) -> pathlib.Path:
        """Write ``metrics.json``; it should carry ``"status"`` (reached, timeout, collision, diverged)."""
        self._metrics = dict(metrics)
        self._metrics.setdefault("status", "complete")
        return write_json(self._require_open() / "metrics.json", self._metrics)

    def write_log(self, log: StepLog | Mapping[str, np.ndarray]) -> pathlib.Path:
        """Write ``log.npz`` from a StepLog or a dict of arrays (else ``self.log`` is written on exit)."""
        arrays = log.arrays() if isinstance(log, StepLog) else dict(log)
        path = write_npz(self._require_open() / "log.npz", arrays)
        self._log_written = True
        return path

    def file(self, name: str) -> pathlib.Path:
        """Path for a media file inside the record (write it to a temporary name and ``os.replace``)."""
        if "/" in name or name.startswith(".") or name in REQUIRED_FILES:
            raise ValueError(f"invalid media file name {name!r}")
        return self._require_open() / name


# ---------------------------------------------------------------------------------------------- loading

@dataclasses.dataclass(frozen=True)
class Record:
    """A loaded run record. ``log`` maps LOG_FIELDS (and any extras) to arrays."""

    path: pathlib.Path
    task_toml: str
    params: dict
    versions: dict
    log: dict[str, np.ndarray]
    metrics: dict

    @property
    def partial(self) -> bool:
        """True for an interrupted run."""
        return self.metrics.get("status") == "interrupted"

    @property
    def n_steps(self) -> int:
        return int(self.log["time"].shape[0])

    @property
    def task_file(self) -> pathlib.Path:
        return self.path / "task.toml"

    @property
    def media(self) -> list[pathlib.Path]:
        """Files beyond the required ones (videos, images)."""
        return sorted(p for p in self.path.iterdir()
                      if p.is_file() and p.name not in REQUIRED_FILES and not p.name.startswith("."))


def empty_log() -> dict[str, np.ndarray]:
    """A log of zero steps (unknown sizes 0, goal NaN), for a run stopped before its first step."""
    out = {name: np.zeros((0,) + tuple(d if isinstance(d, int) else 0 for d in trailing), dtype=dtype)
           for name, (dtype, trailing) in LOG_FIELDS.items()}
    out["goal"] = np.full(3, np.nan)
    return out


def _read_json(path: pathlib.Path) -> dict:
    try:
        obj = json.loads(path.read_text())
    except FileNotFoundError:
        raise MjsoftError("missing from the record", file=str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MjsoftError(f"corrupt JSON ({err})", file=str(path)) from None
    if not isinstance(obj, dict):
        raise MjsoftError(f"must hold a JSON object, got {type(obj).__name__}", file=str(path))
    return obj


def _read_log(path: pathlib.Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            log = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise MjsoftError("missing from the record", file=str(path)) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise MjsoftError(f"corrupt log ({err})", file=str(path)) from None
    check_log(log, file=str(path))
    return log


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


def load_record(path: str | os.PathLike) -> Record:
    """Load and validate a record folder; a missing or corrupt file raises MjsoftError naming it."""
    path = pathlib.Path(path)
    if not path.is_dir():
        raise MjsoftError("not a record folder (no such directory)", file=str(path))
    task = path / "task.toml"
    try:
        task_toml = task.read_text()
    except FileNotFoundError:
        raise MjsoftError("missing from the record", file=str(task)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise MjsoftError(f"unreadable ({err})", file=str(task)) from None
    metrics = _read_json(path / "metrics.json")
    if "status" not in metrics:
        raise MjsoftError("has no 'status'", file=str(path / "metrics.json"), key="status")
    return Record(path=path, task_toml=task_toml, params=_read_json(path / "params.json"),
                  versions=_read_json(path / "versions.json"), log=_read_log(path / "log.npz"),
                  metrics=metrics)


_STALE = re.compile(r"^\..+\.tmp-(\d+)-")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:          # it exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(out_dir: str | os.PathLike) -> list[pathlib.Path]:
    """Delete the hidden ``.<name>.tmp-<pid>-*`` folders left in ``out_dir`` by killed runs (their
    process no longer runs; a running writer's folder is kept); returns what was removed.
    :class:`RecordWriter` calls it on entry."""
    removed = []
    for p in pathlib.Path(out_dir).glob(".*.tmp-*"):
        m = _STALE.match(p.name)
        if m is None or not p.is_dir() or int(m.group(1)) == os.getpid() or _alive(int(m.group(1))):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed
