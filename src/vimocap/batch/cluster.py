"""The Dask side of ``vimocap batch``: a local cluster with capped threads, and the client.

Each worker runs one session at a time (one thread) and its numerical libraries one thread
each (``OMP_NUM_THREADS`` / ``NUMBA_NUM_THREADS`` ... = ``threads``), so ``N`` workers use about
``N`` cores and two workers never fight over the same ones.
"""

from __future__ import annotations

import logging

from vimocap._validate import check_int

log = logging.getLogger(__name__)

__all__ = ["THREAD_VARS", "worker_env", "local_cluster"]

#: The thread-pool variables set for every worker process (see :mod:`vimocap._runtime`).
THREAD_VARS = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _positive_int(name: str, value) -> int:
    check_int(value, name, 1)
    return int(value)


def worker_env(threads: int = 1) -> dict[str, str]:
    """The environment variables that cap a worker's thread pools at ``threads``."""
    threads = _positive_int("threads", threads)
    return {var: str(threads) for var in THREAD_VARS}


def local_cluster(workers: int = 2, *, threads: int = 1, allowed_failures: int = 3, **kwargs):
    """A :class:`dask.distributed.LocalCluster` of ``workers`` processes, one task thread each,
    their thread pools capped at ``threads`` (:func:`worker_env`), no dashboard. A task whose
    worker dies is run again on another worker up to ``allowed_failures`` times (then it fails
    with ``KilledWorker``); a nanny restarts the dead worker. ``kwargs`` go to LocalCluster."""
    from dask.distributed import LocalCluster

    workers = _positive_int("workers", workers)
    check_int(allowed_failures, "allowed_failures", 0)
    options = dict(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                   env=worker_env(threads), scheduler_kwargs={"allowed_failures": allowed_failures})
    options.update(kwargs)
    log.info("starting a local Dask cluster: %d workers, 1 thread each", workers)
    return LocalCluster(**options)
