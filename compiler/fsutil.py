"""Atomic file output: a reader sees the old file or the whole new one, never half."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from compiler.errors import CelloccError


def write_atomic(path: str | Path, data: str | bytes) -> None:
    p = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    directory = p.parent if str(p.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise CelloccError(f"cannot write output: {exc.strerror}", path=str(p)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise CelloccError(f"cannot write output: {exc.strerror}", path=str(p)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
