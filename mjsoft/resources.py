"""Locate the arm and task definitions that ship inside the package (importlib.resources)."""

from __future__ import annotations

import importlib.resources
import pathlib


def _data_dir(name: str) -> pathlib.Path:
    # Installed wheel: models/ and tasks/ are force-included as mjsoft/_data/<name>.
    packaged = importlib.resources.files("mjsoft") / "_data" / name
    if packaged.is_dir():
        return pathlib.Path(str(packaged))
    # Source checkout / editable install: the repository's top-level folders.
    return pathlib.Path(__file__).resolve().parent.parent / name


def models_dir() -> pathlib.Path:
    """Folder that holds the shipped arm definitions (``*.toml``)."""
    return _data_dir("models")


def tasks_dir() -> pathlib.Path:
    """Folder that holds the shipped task definitions (``*.toml``)."""
    return _data_dir("tasks")


def is_path(name_or_path: str | pathlib.Path) -> bool:
    """Whether a reference reads as a file path (``*.toml`` or with a folder) rather than a shipped name."""
    text = str(name_or_path)
    p = pathlib.Path(text)
    return p.suffix == ".toml" or len(p.parts) > 1 or text.startswith(".")


def resolve(name_or_path: str | pathlib.Path, folder: pathlib.Path,
            base_dir: pathlib.Path | None = None) -> pathlib.Path | None:
    """A shipped name (``sim3``) or a path to a TOML file; None when neither exists.

    A path (``*.toml``, or with a folder: ``./my_arm``) is taken relative to ``base_dir`` when given
    (the folder of the file that names it), else to the working directory. A bare name is always
    the shipped ``folder/<name>.toml``: nothing in the working directory can hide it.
    """
    if not is_path(name_or_path):
        candidate = folder / f"{name_or_path}.toml"
        return candidate if candidate.is_file() else None
    p = pathlib.Path(name_or_path)
    if base_dir is not None:
        p = pathlib.Path(base_dir) / p
    return p if p.is_file() else None


def find(name_or_path: str | pathlib.Path, folder: pathlib.Path, kind: str) -> pathlib.Path:
    """:func:`resolve`, or a one-line MjsoftError listing the shipped ``kind`` definitions."""
    path = resolve(name_or_path, folder)
    if path is None:
        from mjsoft.errors import MjsoftError

        raise MjsoftError(f"no such {kind} (shipped: {', '.join(available(folder))}; or give a path to a .toml file)",
                          file=str(name_or_path))
    return path


def available(folder: pathlib.Path) -> list[str]:
    """Names of the shipped definitions in ``folder``."""
    return sorted(p.stem for p in folder.glob("*.toml"))
