"""Many sessions on Dask (``vimocap batch``): :func:`run_batch` runs
:func:`vimocap.pipeline.process_session` per session on a local cluster or any scheduler
(docs/batch.md)."""

from vimocap.batch.cluster import THREAD_VARS, local_cluster, worker_env
from vimocap.batch.run import BATCH_FILE, BATCH_FORMAT, plan_batch, run_batch
from vimocap.batch.task import LOCK_FILE, key_numbers, process_one

__all__ = ["BATCH_FILE", "BATCH_FORMAT", "LOCK_FILE", "THREAD_VARS", "key_numbers", "local_cluster", "plan_batch",
           "process_one", "run_batch", "worker_env"]
