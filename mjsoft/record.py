"""Run records: one folder per run, written atomically, loaded and validated.

A record folder holds (layout and array shapes: renders/README.md)::

    task.toml      the task as resolved (arm, scene, plant), re-loadable with mjsoft.tasks.load_task
    params.json    the run's parameters (controller, seed, time limit, command line ...)
    versions.json  mjsoft, MuJoCo, dm_control, numpy and Python versions
    metrics.json   the run's summary; always has "status"
    log.npz        the per-control-step log (LOG_FIELDS), compressed; absent from a summary record
    model.xml      the compiled model as MJCF (episode records), so a record renders on its own
    *.mp4, *.png   any media

Atomicity: :class:`RecordWriter` writes into a hidden temporary sibling folder, every file itself to a
temporary name then ``os.replace``; on success the folder is renamed to its final name. An exception or
Ctrl-C inside the ``with`` block leaves ``<name>.partial`` with ``metrics.json`` status "interrupted". A
killed process can only leave the hidden ``.<name>.tmp-<host>-<pid>-*`` folder, which the next record
written to the same folder on the same host removes once that process no longer runs (on a folder that
several machines share, each removes only its own).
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
from mjsoft.steplog import StepLog, check_log, empty_log

REQUIRED_FILES = ("task.toml", "params.json", "versions.json", "log.npz", "metrics.json")  # log.npz: full records
MODEL_FILE = "model.xml"
PARTIAL_SUFFIX = ".partial"


def versions() -> dict[str, str]:
    """Versions of mjsoft and what it runs on, for ``versions.json``."""
    import dm_control
    import mujoco

    import mjsoft

    return {"mjsoft": mjsoft.__version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "dm_control": getattr(dm_control, "__version__", "unknown"), "python": platform.python_version(),
            "platform": platform.platform()}




# ---------------------------------------------------------------------------------------------- writing

def _atomic(path: pathlib.Path, write) -> pathlib.Path:
    """``write(file)`` into a temporary sibling of ``path``, flushed to disk, then renamed to ``path``."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _atomic_write_bytes(path: pathlib.Path, data: bytes) -> pathlib.Path:
    return _atomic(path, lambda f: f.write(data))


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


def write_json(path: str | os.PathLike, obj) -> pathlib.Path:
    """Write ``obj`` as indented JSON, atomically (temporary name, then rename)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=2, sort_keys=False, default=_json_default, allow_nan=True)
    _atomic_write_bytes(path, (text + "\n").encode())
    return path


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> pathlib.Path:
    """Write arrays into a compressed ``.npz``, atomically."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    return _atomic(pathlib.Path(path), lambda f: np.savez_compressed(f, **arrays))


def default_name(*parts: str, stamp: bool = True) -> str:
    """A record folder name, file-system safe: ``<part>-<part>...[-<UTC time>]``."""
    if stamp:
        parts = (*parts, datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S"))
    return re.sub(r"[^A-Za-z0-9._-]+", "-", "-".join(parts or ("run",)))


class RecordWriter:
    """Writes one run record atomically. Use as a context manager::

        with RecordWriter("renders", default_name("plane", "mfi")) as rec:
            rec.write_task(task)                  # a TaskSpec (its .to_toml()) or TOML text
            rec.write_params({"policy": "mfi", "seed": 0})
            rec.log.set_static(goal=scene.goal)
            for ...:
                rec.log.append(time=t, ..., qpos=data.qpos)
            rec.write_metrics({"status": "reached", ...})
        rec.path                                  # the final folder

    ``versions.json`` is written on entry. On leaving the block the log (``rec.log`` unless
    :meth:`write_log` was called; none with ``steps=False``, a summary record) is written and the folder
    renamed to ``out_dir/name``. On an exception (KeyboardInterrupt included) it is renamed to
    ``out_dir/name.partial`` instead, with ``metrics.json`` status "interrupted" (and the metrics written
    before, under "metrics_before_interrupt"), and the exception propagates. A taken name gets ``-2`` ...
    """

    def __init__(self, out_dir: str | os.PathLike = "renders", name: str | None = None, *, steps: bool = True):
        self.out_dir = pathlib.Path(out_dir)
        self.name = name or default_name()
        if not self.name or "/" in self.name or self.name.startswith("."):
            raise MjsoftError(f"invalid record name {self.name!r}", file=str(self.out_dir))
        self.log = StepLog()
        self.path: pathlib.Path | None = None   # the working folder inside the block, the final one after
        self.partial = False                    # True after an interrupted block
        self._metrics: dict | None = None
        self._log_written = not steps
        self._tmp: pathlib.Path | None = None

    # -- context manager
    def __enter__(self) -> RecordWriter:
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            remove_stale_temporaries(self.out_dir)
            self._tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{self.name}.tmp-{_host()}-{os.getpid()}-",
                                                      dir=self.out_dir))
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self._tmp, 0o777 & ~umask)   # a normal folder once renamed (mkdtemp makes it 0700)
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
        if not (tmp / "task.toml").exists():
            _atomic_write_bytes(tmp / "task.toml", b"# task not written before the run stopped\n")
        if not (tmp / "params.json").exists():
            write_json(tmp / "params.json", {})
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
        """Write ``task.toml`` from a TaskSpec (its ``to_toml()``) or from TOML text."""
        text = task if isinstance(task, str) else task.to_toml()
        return _atomic_write_bytes(self._require_open() / "task.toml", text.encode())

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

    def write_model(self, xml: str) -> pathlib.Path:
        """Write ``model.xml``, the compiled model as MJCF (``MjSpec.to_xml()``)."""
        return _atomic_write_bytes(self._require_open() / MODEL_FILE, xml.encode())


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
        """True for an interrupted run (a rig run killed before it finished says "partial")."""
        return self.metrics.get("status") in ("interrupted", "partial")

    @property
    def rig(self) -> bool:
        """True for a record of a rig run (``mjsoft drive``): commands and pressures, no simulated state."""
        return self.params.get("kind") == "rig"

    @property
    def n_steps(self) -> int:
        return int(self.log["time"].shape[0])

    @property
    def task_file(self) -> pathlib.Path:
        return self.path / "task.toml"

    @property
    def model_file(self) -> pathlib.Path | None:
        """The record's ``model.xml``, or None (a record written before records kept their model)."""
        path = self.path / MODEL_FILE
        return path if path.is_file() else None


def _read_text(path: pathlib.Path) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        raise MjsoftError("missing from the record", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise MjsoftError(f"unreadable ({err})", file=str(path)) from None


def _read_json(path: pathlib.Path) -> dict:
    try:
        obj = json.loads(_read_text(path))
    except json.JSONDecodeError as err:
        raise MjsoftError(f"corrupt JSON ({err})", file=str(path)) from None
    if not isinstance(obj, dict):
        raise MjsoftError(f"must hold a JSON object, got {type(obj).__name__}", file=str(path))
    return obj


def _read_log(path: pathlib.Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            log = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise MjsoftError("missing from the record (a --log summary record keeps no per-step log)",
                          file=str(path)) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise MjsoftError(f"corrupt log ({err})", file=str(path)) from None
    check_log(log, file=str(path))
    return log


def load_record(path: str | os.PathLike, *, steps: bool = True) -> Record:
    """Load and validate a record folder; a missing or corrupt file raises MjsoftError naming it.

    ``steps=False`` also loads a summary record (no ``log.npz``: its log is empty).
    """
    path = pathlib.Path(path)
    if not path.is_dir():
        raise MjsoftError("not a record folder (no such directory)", file=str(path))
    task_toml = _read_text(path / "task.toml")
    metrics = _read_json(path / "metrics.json")
    if "status" not in metrics:
        raise MjsoftError("has no 'status'", file=str(path / "metrics.json"), key="status")
    return Record(path=path, task_toml=task_toml, params=_read_json(path / "params.json"),
                  versions=_read_json(path / "versions.json"),
                  log=_read_log(path / "log.npz") if steps or (path / "log.npz").exists() else empty_log(),
                  metrics=metrics)


_STALE = re.compile(r"^\..+\.tmp-([A-Za-z0-9_]+)-(\d+)-")


def _host() -> str:
    """This machine's name, with no ``-`` (the temporary folder's name splits at them)."""
    return re.sub(r"[^A-Za-z0-9]", "_", platform.node()) or "host"


def remove_stale_temporaries(out_dir: str | os.PathLike) -> list[pathlib.Path]:
    """Delete the hidden ``.<name>.tmp-<host>-<pid>-*`` folders left in ``out_dir`` by killed runs on this
    host (their process no longer runs; a running writer's folder, and another host's, are kept);
    returns what was removed. :class:`RecordWriter` calls it on entry."""
    removed = []
    for p in pathlib.Path(out_dir).glob(".*.tmp-*"):
        m = _STALE.match(p.name)
        if m is None or not p.is_dir() or m.group(1) != _host() or int(m.group(2)) == os.getpid():
            continue
        try:
            os.kill(int(m.group(2)), 0)
            continue                 # the writer still runs
        except ProcessLookupError:
            pass
        except OSError:              # it exists, owned by someone else
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed
