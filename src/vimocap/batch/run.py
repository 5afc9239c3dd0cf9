"""``vimocap batch``: :func:`vimocap.pipeline.process_session` for many sessions on Dask.

One task per session, on a local cluster (:func:`vimocap.batch.cluster.local_cluster`) or any
scheduler. Session ``S`` goes to ``<out>/<S's folder name>/``; the per-session records go to
``<out>/batch.json``, rewritten (atomically) as each session ends. A session already finished
with the same configuration is skipped; an interrupted one is resumed. The results equal the
sessions' one-by-one runs (the pipeline is deterministic), bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
import uuid
from pathlib import Path

from vimocap._validate import check_int
from vimocap.batch.task import key_numbers, process_one
from vimocap.pipeline import SUMMARY_FILE, PipelineConfig, finished
from vimocap.results.format import load_result, write_atomic_bytes

log = logging.getLogger(__name__)

__all__ = ["BATCH_FILE", "BATCH_FORMAT", "plan_batch", "run_batch"]

BATCH_FILE = "batch.json"
BATCH_FORMAT = "vimocap.batch"
BATCH_VERSION = 1


def plan_batch(sessions, out) -> list[tuple[Path, Path]]:
    """``(session folder, its output folder)`` per session, both absolute; ValueError on two
    sessions with the same folder name (their outputs would collide)."""
    if isinstance(sessions, (str, Path)):
        raise ValueError(f"sessions: expected a list of session folders, got the single path {sessions!r}")
    sessions = list(sessions)
    if not sessions:
        raise ValueError("sessions: expected one or more session folders, got none")
    out = Path(out).resolve()
    plan = []
    seen: dict[str, str] = {}  # folder name -> session as given
    for s in sessions:
        folder = Path(s).resolve()
        name = folder.name
        if not name:
            raise ValueError(f"sessions: {s!r} has no folder name to name its output after")
        if name == BATCH_FILE:
            raise ValueError(f"sessions: {s!r}: a session folder may not be named {BATCH_FILE!r}")
        if name in seen:
            raise ValueError(f"sessions: {seen[name]!r} and {str(s)!r} have the same folder name {name!r}; "
                             f"their outputs ({out / name}) would collide: rename one or run two batches")
        seen[name] = str(s)
        plan.append((folder, out / name))
    return plan


def _already_done(out_dir: Path, config: PipelineConfig) -> dict | None:
    """The summary of a session finished with this configuration, else None."""
    try:
        if not finished(out_dir, config.modes):
            return None
        for m in config.modes:
            table = config.track.with_mode(m).as_table()
            if dict(load_result(out_dir / f"result-{m}").config) != table:
                log.info("%s: finished with another tracking configuration; running it again", out_dir)
                return None
        return json.loads((out_dir / SUMMARY_FILE).read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:  # unreadable: the run reports it (or rewrites it)
        log.info("%s: not taken as finished (%s)", out_dir, exc)
        return None


def _config_dict(config: PipelineConfig) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))


def _write(out: Path, doc: dict) -> None:
    write_atomic_bytes(out / BATCH_FILE, json.dumps(doc, indent=1, allow_nan=False).encode("utf-8"))


def _counts(records) -> dict:
    counts = {"ok": 0, "failed": 0, "skipped": 0, "pending": 0}
    for r in records:
        counts[r["status"]] += 1
    return counts


def _check_count(name: str, value, low: int) -> int:
    check_int(value, name, low)
    return int(value)


def _connect(scheduler, workers: int, threads: int, allowed_failures: int):
    """(client, cluster we started or None, address)."""
    from dask.distributed import Client

    if scheduler is None:
        from vimocap.batch.cluster import local_cluster

        cluster = local_cluster(workers, threads=threads, allowed_failures=allowed_failures)
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
        return client, cluster, cluster.scheduler_address
    try:
        client = Client(scheduler)
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"scheduler: could not connect to {scheduler!r} ({exc})") from None
    return client, None, client.scheduler.address


def run_batch(sessions, out, config: PipelineConfig = PipelineConfig(), *, scheduler=None, workers: int = 2,
              threads: int = 1, retries: int = 1, allowed_failures: int = 3, on_result=None) -> dict:
    """Process ``sessions`` (folders) into ``out`` on Dask; returns (and writes to
    ``<out>/batch.json``) the batch: per session its status (ok / failed / skipped), seconds,
    error and the key numbers of its summary.

    scheduler: None for a local cluster of ``workers`` processes (one task thread each, thread
    pools capped at ``threads``, a task whose worker dies retried ``allowed_failures`` times),
    or a scheduler address (``tcp://host:8786``) or a Dask cluster object (e.g. dask-jobqueue's
    ``SLURMCluster``): its workers must see the same paths and have vimocap installed.
    retries: Dask's re-runs of a task that raised (a session's own error does not raise: it is
    reported). on_result: called with each session's record as it ends (skipped ones first).
    """
    if not isinstance(config, PipelineConfig):
        raise ValueError(f"config: expected a PipelineConfig, got {type(config).__name__}")
    workers = _check_count("workers", workers, 1)
    threads = _check_count("threads", threads, 1)
    retries = _check_count("retries", retries, 0)
    allowed_failures = _check_count("allowed_failures", allowed_failures, 0)
    plan = plan_batch(sessions, out)
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    records = []
    for session, out_dir in plan:
        rec = {"name": out_dir.name, "session": str(session), "out": str(out_dir), "status": "pending",
               "seconds": 0.0, "error": None}
        done = _already_done(out_dir, config)
        if done is not None:
            rec["status"] = "skipped"
            rec.update(key_numbers(done))
        records.append(rec)
    doc = {"format": BATCH_FORMAT, "version": BATCH_VERSION, "out": str(out), "complete": False,
           "scheduler": None, "workers": None, "config": _config_dict(config), "seconds": 0.0, "counts": _counts(records),
           "sessions": records}
    _write(out, doc)
    if on_result is not None:
        for rec in records:
            if rec["status"] == "skipped":
                on_result(rec)
    todo = [i for i, rec in enumerate(records) if rec["status"] == "pending"]
    log.info("batch of %d sessions into %s: %d to run, %d finished already", len(records), out, len(todo),
             len(records) - len(todo))
    if todo and scheduler is None:
        from vimocap.precompile import wait_precompiled

        # once here, into the cache the local workers share, rather than in every worker at once
        wait_precompiled((config.track.tracker.shape,))
    if todo:
        _run_pending(records, todo, doc, out, config, scheduler, workers, threads, retries, allowed_failures,
                     on_result, t0)
    doc["complete"] = True
    doc["seconds"] = time.perf_counter() - t0
    doc["counts"] = _counts(records)
    _write(out, doc)
    log.info("batch done in %.1f s: %s", doc["seconds"], doc["counts"])
    return doc


def _run_pending(records, todo, doc, out, config, scheduler, workers, threads, retries, allowed_failures,
                 on_result, t0) -> None:
    from dask.distributed import as_completed

    client, cluster, address = _connect(scheduler, workers, threads, allowed_failures)
    doc["scheduler"] = address
    try:
        n = len(client.scheduler_info(n_workers=-1).get("workers", {})) if cluster is None else workers
        if n == 0:
            log.warning("the scheduler %s has no workers yet: the sessions wait for some", address)
        doc["workers"] = n
        tag = uuid.uuid4().hex[:8]
        futures, index = [], {}
        for i in todo:
            rec = records[i]
            fut = client.submit(process_one, rec["session"], rec["out"], config, threads,
                                key=f"vimocap-batch-{rec['name']}-{tag}", retries=retries, pure=False)
            futures.append(fut)
            index[fut.key] = i
        for fut in as_completed(futures):
            i = index[fut.key]
            records[i] = _record_of(fut, records[i])
            fut.release()
            rec = records[i]
            if rec["status"] == "ok":
                log.info("%s: ok in %.1f s", rec["name"], rec["seconds"])
            else:
                log.warning("%s: failed: %s", rec["name"], rec["error"])
            doc["counts"] = _counts(records)
            doc["seconds"] = time.perf_counter() - t0
            _write(out, doc)
            if on_result is not None:
                on_result(rec)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _record_of(fut, pending: dict) -> dict:
    """The session's record from its finished (or erred, or cancelled) future."""
    if fut.status == "finished":
        rec = dict(pending)
        rec.update(fut.result())
        return rec
    rec = dict(pending, status="failed")
    if fut.cancelled():
        rec.update(error="cancelled (the scheduler or the client went away)", error_type="CancelledError")
    else:
        exc = fut.exception()
        rec.update(error=str(exc) or type(exc).__name__, error_type=type(exc).__name__)
    return rec
