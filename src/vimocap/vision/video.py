"""Video files decoded frame by frame.

Kept apart from :mod:`vimocap.vision.observations` so that a process that only decodes (a
``vimocap detect`` worker) imports OpenCV and nothing of the camera model.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

__all__ = ["read_video_frames"]


def read_video_frames(path, *, backend: str = "opencv", grey: bool = False) -> Iterator[np.ndarray]:
    """Decode a video frame by frame: (H, W, 3) uint8 BGR (or (H, W) grey) per frame, in order.

    backend: ``"opencv"`` (cv2.VideoCapture, FFMPEG) or ``"pyav"`` (PyAV; needs the ``av`` package).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: video file not found")
    if backend == "opencv":
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise ValueError(f"{path}: OpenCV cannot open the video")
        try:
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if grey else frame
        finally:
            cap.release()
    elif backend == "pyav":
        import av

        try:
            container = av.open(str(path))
        except av.error.FFmpegError as exc:
            raise ValueError(f"{path}: PyAV cannot open the video: {exc}") from None
        with container:
            for vf in container.decode(video=0):
                yield vf.to_ndarray(format="gray" if grey else "bgr24")
    else:
        raise ValueError(f"backend: expected 'opencv' or 'pyav', got {backend!r}")
