"""Person masks of a static camera by background subtraction, offline (no detector, no keypoints).

The background is the per-pixel median of frames spread over the *whole* video (a subject who
covers a pixel for less than half of the video is not in it); OpenCV's MOG2 or KNN subtractor
learns that image, then compares every frame with it without learning: a subject who stands still
at the start is not absorbed into the background, as an online subtractor would do. Shadows
(OpenCV's shadow detection: darker, same chroma, value 127) count as background; a morphological
opening removes specks and a closing fills small holes; the largest blob is kept (the subject).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from vimocap._validate import check_choice, check_int, check_number

__all__ = ["BACKGROUND_METHODS", "OfflineBackgroundConfig", "offline_background_masks"]

BACKGROUND_METHODS = ("mog2", "knn")


@dataclass(frozen=True)
class OfflineBackgroundConfig:
    """method: ``"mog2"`` or ``"knn"``. learn_frames: frames, evenly spread over the video, that the
    model learns from. threshold: MOG2's ``varThreshold`` (squared Mahalanobis distance) or KNN's
    ``dist2Threshold`` (squared distance, 8-bit units); None: OpenCV's default. open_px, close_px:
    opening / closing kernel diameters at the video's resolution (0: none). largest_component:
    keep only the largest blob."""

    method: str = "mog2"
    learn_frames: int = 120
    threshold: float | None = None
    open_px: int = 5
    close_px: int = 9
    largest_component: bool = True

    def __post_init__(self) -> None:
        check_choice(self.method, "method", BACKGROUND_METHODS)
        check_int(self.learn_frames, "learn_frames", 1)
        check_int(self.open_px, "open_px", 0)
        check_int(self.close_px, "close_px", 0)
        check_number(self.threshold, "threshold", 0.0, optional=True)
        if self.threshold == 0:
            raise ValueError(f"threshold: expected None or a positive number, got {self.threshold!r}")

    def subtractor(self, history: int):
        if self.method == "mog2":
            return cv2.createBackgroundSubtractorMOG2(history=history, detectShadows=True,
                                                      **({} if self.threshold is None else
                                                         {"varThreshold": float(self.threshold)}))
        return cv2.createBackgroundSubtractorKNN(history=history, detectShadows=True,
                                                 **({} if self.threshold is None else
                                                    {"dist2Threshold": float(self.threshold)}))


def offline_background_masks(frames: Callable[[], Iterable[np.ndarray]], n_frames: int,
                             config: OfflineBackgroundConfig = OfflineBackgroundConfig()) -> Iterator[np.ndarray]:
    """0/1 uint8 masks (H, W), one per frame of ``frames()`` (a function returning a fresh iterator of
    BGR frames: the video is read twice, to learn and to apply). n_frames: the video's frame count."""
    # imported here: vision.observations loads the camera model, which a detection worker never needs
    from vimocap.vision.observations import keep_largest_component

    if n_frames < 1:
        raise ValueError(f"n_frames: expected >= 1, got {n_frames}")
    every = max(1, n_frames // config.learn_frames)
    sample = [img for i, img in enumerate(frames()) if i % every == 0]
    if not sample:
        raise ValueError("frames: the video gave no frame")
    background = np.median(np.stack(sample), axis=0).astype(np.uint8)
    sub = config.subtractor(history=10)
    for _ in range(10):
        sub.apply(background, learningRate=-1)
    k_open = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (config.open_px,) * 2) if config.open_px else None
    k_close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (config.close_px,) * 2) if config.close_px else None
    # KNN turns a rate of exactly 0 into sample-update intervals of log(0.7) / log(1) (it then keeps
    # learning); a vanishing rate makes them practically infinite, as MOG2's 0 does
    rate = 0.0 if config.method == "mog2" else 1e-9
    for img in frames():
        m = (sub.apply(img, learningRate=rate) == 255).astype(np.uint8)
        if k_open is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k_open)
        if k_close is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k_close)
        yield keep_largest_component(m) if config.largest_component else m
