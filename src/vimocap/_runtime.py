"""Process-wide defaults that must be set before numba or BLAS load."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

_THREAD_VARS = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _writable(path: Path) -> bool:
    if path.is_dir() and os.access(path, os.W_OK | os.X_OK):
        return True  # the usual case: no file written at every import
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-probe"
        probe.touch()
        probe.unlink()
    except OSError:
        return False
    return True


_IMPORT = re.compile(r"^\s*from (vimocap(?:\.\w+)+) import", re.MULTILINE)


def kernel_fingerprint(package: Path) -> str:
    """A digest of the source of the package's numba kernels: every module under ``package`` that
    mentions ``njit``, and the package modules those import from (their constants and inlined
    functions are compiled into the kernels). 16 hex digits.

    Why: numba's on-disk cache checks only the timestamp and size of the file that defines a
    kernel, so a kernel that inlines a function or freezes a constant from another module keeps
    the old machine code when only that module changes (an upgrade, an edit); a cache folder per
    fingerprint makes every such change compile afresh."""
    package = Path(package)
    texts: dict[Path, bytes] = {}
    for f in sorted(package.rglob("*.py")):
        data = f.read_bytes()
        if b"njit" in data:
            texts[f] = data
    for data in list(texts.values()):
        for mod in _IMPORT.findall(data.decode("utf-8", "replace")):
            parts = mod.split(".")[1:]
            for cand in (package.joinpath(*parts).with_suffix(".py"), package.joinpath(*parts, "__init__.py")):
                if cand.is_file() and cand not in texts:
                    texts[cand] = cand.read_bytes()
    h = hashlib.sha1()
    for f in sorted(texts):
        h.update(f.relative_to(package).as_posix().encode() + b"\0" + texts[f] + b"\0")
    return h.hexdigest()[:16]


def configure_runtime(max_threads: int | None = None) -> None:
    """Set ``NUMBA_CACHE_DIR`` to a writable folder (one per :func:`kernel_fingerprint`) and cap
    thread pools.

    Only fills in variables that are unset, so a user's environment wins.
    ``max_threads`` defaults to ``min(os.cpu_count(), 2)``.
    """
    if "NUMBA_CACHE_DIR" not in os.environ:
        try:
            key = kernel_fingerprint(Path(__file__).resolve().parent)
        except OSError:  # an unreadable install: numba's own per-file checks only
            key = "unversioned"
        candidates = [
            Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "vimocap" / "numba" / key,
            Path(tempfile.gettempdir()) / f"vimocap-numba-{os.getuid() if hasattr(os, 'getuid') else 0}" / key,
        ]
        for cand in candidates:
            if _writable(cand):
                os.environ["NUMBA_CACHE_DIR"] = str(cand)
                break
    n = max_threads if max_threads is not None else min(os.cpu_count() or 1, 2)
    for var in _THREAD_VARS:
        os.environ.setdefault(var, str(n))
