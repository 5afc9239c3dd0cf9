"""Small shared helpers for output files: atomic writes and plain (TOML/JSON-ready) values."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["write_atomic_bytes", "write_atomic_text", "to_plain", "folder_lock", "LOCK_FILE"]


def write_atomic_bytes(path, data: bytes, *, fsync: bool = True) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, fsync and a rename:
    readers see the old file or the new one, never a part (the file gets the usual umask mode).

    fsync False: no flush to the disk before the rename (a killed process still leaves the old file
    or the new one; a power cut may leave an empty or torn one, so a caller that writes many small
    files this way checks them when it resumes)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if fsync:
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


#: The lock file of a folder being written by one process (``vimocap track --out RESULT``).
LOCK_FILE = ".vimocap.lock"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except OSError:
        return False
    try:  # Linux: a killed process not yet reaped by its parent (a zombie) runs no more
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2:][:1] != "Z"
    except (OSError, ValueError):
        return True


def _lock_owner(path: Path) -> tuple[int | None, str | None]:
    """(pid, host) written in a lock file; (None, None) where it cannot be read (a torn write)."""
    pid = host = None
    try:
        for line in path.read_text(encoding="utf-8").splitlines():
            key, _, value = line.partition("=")
            if key == "pid":
                pid = int(value)
            elif key == "host":
                host = value
    except (OSError, ValueError):
        return None, None
    return pid, host


@contextlib.contextmanager
def folder_lock(folder, what: str = "vimocap"):
    """Hold ``folder/.vimocap.lock`` (holding this process's pid and host) for the block.

    A lock of a live process raises ValueError naming its pid; the lock of a process that no
    longer runs on this host is taken over with a warning. The lock is removed on leaving the
    block, and so is ``folder`` where this call created it and left it empty (a refused run
    leaves nothing behind).
    """
    import logging
    import socket

    log = logging.getLogger(__name__)
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    host = socket.gethostname()
    text = f"pid={os.getpid()}\nhost={host}\nwhat={what}\n"
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid, owner_host = _lock_owner(path)
            if owner_host is not None and owner_host != host:
                raise ValueError(f"{folder}: locked by process {pid} on host {owner_host} ({path}); another run "
                                 f"writes there. Wait for it, or delete {path} if no run is alive") from None
            if pid is not None and _pid_alive(pid):
                raise ValueError(f"{folder}: another run (pid {pid}) is writing there ({path}); wait for it to "
                                 f"end or choose another folder") from None
            log.warning("%s: taking over the stale lock %s of %s (no such process now)", folder, path,
                        f"pid {pid}" if pid is not None else "an unreadable owner")
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        break
    else:
        raise ValueError(f"{folder}: could not take the lock {path} (another run keeps taking it)")
    try:
        yield path
    finally:
        if _lock_owner(path)[0] == os.getpid():
            path.unlink(missing_ok=True)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only where empty
