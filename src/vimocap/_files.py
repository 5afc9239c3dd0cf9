"""Small shared helpers for output files: atomic writes and plain (TOML/JSON-ready) values."""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["write_atomic_bytes", "write_atomic_text", "to_plain"]


def write_atomic_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, fsync and a rename:
    readers see the old file or the new one, never a part (the file gets the usual umask mode)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_atomic_text(path, text: str) -> None:
    """:func:`write_atomic_bytes` of UTF-8 text with ``\\n`` line endings."""
    write_atomic_bytes(path, text.encode("utf-8"))


def to_plain(value, *, drop_none: bool = False):
    """Values as plain Python for TOML/JSON: mappings and dataclasses -> dicts, tuples and arrays ->
    lists, numpy scalars -> Python, NaN/inf -> None (dropped from dicts with ``drop_none``, as TOML
    has no null), anything else -> ``str``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            p = to_plain(v, drop_none=drop_none)
            if p is not None or not drop_none:
                out[str(k)] = p
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [to_plain(v, drop_none=drop_none) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, os.PathLike):
        return Path(value).as_posix()
    return str(value)
