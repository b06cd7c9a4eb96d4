"""Where the shipped templates and rig files are, installed or in a checkout."""
from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """The `templates` or `targets` folder: inside the installed package, or at the checkout's top."""
    for candidate in (_PKG / name, _PKG.parent / name):
        if candidate.is_dir() and any(candidate.iterdir()):
            return candidate
    raise FileNotFoundError(f"cellocc data folder {name!r} not found next to {_PKG}")


def default_target() -> Path:
    return data_dir("targets") / "ur5e_cello.yaml"
