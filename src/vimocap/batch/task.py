"""What a Dask worker runs for one session of ``vimocap batch``: :func:`process_one`.

It never raises for a session's own failure (a folder that is not a session, a corrupt
``session.toml``, a tracking error): it returns a record with ``status = "failed"`` and the
exception text, so one bad session does not stop the others. A worker that dies mid-session
leaves only complete files behind (every write is atomic) and an unfinished RESULT that the
next attempt resumes from its checkpoint.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import time
import traceback
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["LOCK_FILE", "process_one", "key_numbers", "unfinished_modes"]

#: Held (``flock``) by the process working on a session's output folder; the kernel drops it
#: when that process dies, so a retry after a killed worker is never locked out.
LOCK_FILE = ".batch.lock"

# Per mode, the numbers of the evaluation copied into batch.json.
_RESULT_KEYS = ("frames", "complete", "fps", "seconds", "mpjpe_mm", "pa_mpjpe_mm", "validation_deg_mean",
                "validation_deg_rms")


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def key_numbers(summary: dict) -> dict:
    """The per-session numbers of a ``summary.json`` that go into ``batch.json``: per mode
    frames, fps, MPJPE, validation errors; per stage its seconds."""
    results = {}
    for mode, ev in (summary.get("results") or {}).items():
        results[mode] = {k: _finite(ev[k]) for k in _RESULT_KEYS if k in ev}
    stages = {k: _finite(v.get("seconds")) for k, v in (summary.get("stages") or {}).items()
              if isinstance(v, dict)}
    return {"results": results, "stages": stages, "pipeline_seconds": _finite(summary.get("seconds"))}


def unfinished_modes(out: Path, modes) -> list[str]:
    """The modes whose RESULT in ``out`` is there but unfinished (a run will resume them)."""
    from vimocap.results.format import RESULT_FILE, load_result

    found = []
    for m in modes:
        r = Path(out) / f"result-{m}"
        if (r / RESULT_FILE).is_file():
            try:
                if not load_result(r).complete:
                    found.append(m)
            except ValueError as exc:  # reported by the run itself
                log.warning("%s: unreadable result (%s)", r, exc)
    return found


@contextlib.contextmanager
def _locked(out: Path):
    try:
        import fcntl
    except ImportError:  # no flock (Windows): one batch per output folder is the user's business
        yield
        return
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RuntimeError(f"{out}: another process is working on this session's output "
                               f"({out / LOCK_FILE} is locked); run one batch per output folder") from None
        yield
    finally:
        os.close(fd)  # releases the lock


def _remove_stale_temporaries(out: Path, modes) -> None:
    """Temporary files of atomic writes left by a killed process (only while holding the lock)."""
    for folder in [out, *(out / f"result-{m}" for m in modes)]:
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            if p.name.startswith(".") and p.name.endswith(".tmp") and p.is_file():
                log.info("removing %s (left by an interrupted write)", p)
                p.unlink(missing_ok=True)


def _cap_threads(threads: int) -> None:
    """Numba's and OpenCV's threads for this task (a worker started elsewhere may allow more;
    OpenCV's pool ignores the environment and would take every core)."""
    import cv2
    import numba

    # NUMBA_NUM_THREADS is set on numba.config at import, from the environment: the stubs cannot see it
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    cv2.setNumThreads(threads)


def process_one(session: str, out: str, config, threads: int = 1) -> dict:
    """Run :func:`vimocap.pipeline.process_session` on ``session`` into ``out``; returns the
    session's record for ``batch.json`` (status ok / failed, seconds, error, key numbers)."""
    from vimocap.pipeline import process_session

    t0 = time.perf_counter()
    out_p = Path(out)
    record = {"name": out_p.name, "session": session, "out": out, "status": "failed", "seconds": 0.0,
              "error": None, "worker": f"{socket.gethostname()}:{os.getpid()}", "resumed": []}
    try:
        _cap_threads(threads)
        out_p.mkdir(parents=True, exist_ok=True)
        with _locked(out_p):
            _remove_stale_temporaries(out_p, config.modes)
            record["resumed"] = unfinished_modes(out_p, config.modes)
            summary = process_session(session, out_p, config, progress=False)
    except Exception as exc:  # noqa: BLE001 - a session's failure goes into its record; the batch goes on
        log.warning("%s: failed: %s", session, exc)
        record.update(error=str(exc) or type(exc).__name__, error_type=type(exc).__name__,
                      traceback=traceback.format_exc())
    else:
        record["status"] = "ok"
        record.update(key_numbers(summary))
    record["seconds"] = time.perf_counter() - t0
    return record
