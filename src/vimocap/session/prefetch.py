"""Reading ahead: an iterator's items made in a background thread while the consumer works.

The tracker's frames are read from disk (mask PNGs decoded and resized, keypoints mapped and
their left/right swaps undone) in the same process that tracks them. OpenCV's decoding and
resizing and most NumPy work release the GIL, and between its parallel energy kernels the
tracker runs on one core, so a thread that prepares the next frames overlaps most of the
reading with the tracking. The items and their order are those of the iterator itself.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

from vimocap._validate import check_int

T = TypeVar("T")

_END = object()


class _Failed:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def prefetched(items: Iterable[T], depth: int = 2) -> Iterator[T]:
    """The items of ``items`` in order, each made up to ``depth`` (>= 1) items ahead of the
    consumer in a daemon thread. An exception of the iterator is raised in the consumer at the
    item where it happened; a consumer that stops early (``close()``, or the generator dropped)
    stops the thread after the item it is making. ``depth = 0``: the iterator itself, unthreaded."""
    check_int(depth, "depth", 0)
    if depth == 0:
        yield from items
        return
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(item):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put(_Failed(exc))
            return
        put(_END)

    worker = threading.Thread(target=produce, name="vimocap-prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, _Failed):
                raise item.exc
            yield item
    finally:
        stop.set()
        worker.join(timeout=5.0)
