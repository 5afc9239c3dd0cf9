"""Camera calibration: intrinsics from checkerboard views, extrinsics from a board or known scene points.

Intrinsics (:func:`calibrate_intrinsics`): the board's inner corners are found with
``cv2.findChessboardCorners`` (on a downscaled copy for speed, falling back to full resolution) and
refined with ``cv2.cornerSubPix`` at full resolution; ``cv2.calibrateCameraExtended`` fits ``K`` and
the distortion. Outlier views are then dropped by this rule:

    while more than ``min_images`` views remain, drop the worst view and recalibrate if its RMS
    reprojection error exceeds ``max(outlier_factor * median view RMS, outlier_floor_px)``
    (defaults: 2 x median, 0.5 px floor, so views that are all good are never dropped).

Extrinsics (:func:`extrinsics_from_points`, :func:`extrinsics_from_board`): ``cv2.solvePnP`` (IPPE for
planar point sets, SQPnP otherwise) followed by ``cv2.solvePnPRefineLM``. They define the world
frame ``W``: by the scene points' coordinates, or by the board (see :func:`extrinsics_from_board`).

Convention: pixel coordinates as in :mod:`vimocap.vision.camera` (OpenCV's); the board frame ``B`` has
its origin at the first corner OpenCV reports, x along a row of corners (``columns`` of them), y
along a column (``rows`` of them), z = x cross y, board plane z = 0; metres.
"""

from __future__ import annotations

import glob
import logging
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vimocap._validate import check_int, check_matrices, check_positive, check_vectors
from vimocap.geometry import is_rotation_matrix, rot_x
from vimocap.vision.camera import Camera

__all__ = [
    "Checkerboard",
    "DetectionOptions",
    "IntrinsicsOptions",
    "DroppedImage",
    "IntrinsicsResult",
    "ExtrinsicsResult",
    "IMAGE_EXTENSIONS",
    "collect_images",
    "is_video",
    "read_video_frames",
    "detect_checkerboard",
    "canonical_corner_order",
    "calibrate_intrinsics",
    "calibrate_intrinsics_from_corners",
    "extrinsics_from_points",
    "extrinsics_from_board",
    "view_reprojection_rms",
]

log = logging.getLogger(__name__)

#: File extensions taken as images when a folder is given.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
_VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)


# ============================================================================ board
@dataclass(frozen=True)
class Checkerboard:
    """A checkerboard by its inner corners.

    columns: inner corners along a row (the board's x axis); rows: inner corners along a column (y);
    square: square side, metres. ``pattern_size = (columns, rows)`` is OpenCV's ``patternSize``.

    Convention: ``"4x7"`` means ``columns=4, rows=7`` (Pose2Sim's ``intrinsics_corners_nb = [4, 7]``,
    passed to OpenCV as is). A board with 4 x 7 inner corners is found as ``(4, 7)`` and as ``(7, 4)``:
    the two are the same corners listed in a different order, and since :meth:`object_points` follows
    the same order, the intrinsics come out identical either way. The order matters only for the
    board frame (which corner is the origin, which way x points) used by :func:`extrinsics_from_board`.
    """

    columns: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        for key in ("columns", "rows"):
            v = getattr(self, key)
            check_int(v, f"{key} (inner corners)", 2)
            object.__setattr__(self, key, int(v))
        object.__setattr__(self, "square", check_positive(self.square, "square"))
        if self.square > 1.0:
            log.warning("checkerboard square %.4g m is larger than 1 m: is it in millimetres? (vimocap uses metres)",
                        self.square)

    @classmethod
    def parse(cls, spec: str, square: float) -> Checkerboard:
        """``"4x7"`` (columns x rows of inner corners) and the square side in metres."""
        parts = str(spec).lower().replace("×", "x").split("x")
        try:
            cols, rows = (int(p) for p in parts)
        except ValueError:
            raise ValueError(f"board: expected COLUMNSxROWS of inner corners such as '4x7', got {spec!r}") from None
        return cls(cols, rows, square)

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (self.columns, self.rows)

    @property
    def n_corners(self) -> int:
        return self.columns * self.rows

    def object_points(self) -> np.ndarray:
        """(columns * rows, 3) corner coordinates in the board frame (metres), in OpenCV's detection order:
        corner ``k`` is at ``(k % columns, k // columns, 0) * square``."""
        k = np.arange(self.n_corners)
        return np.stack([(k % self.columns) * self.square, (k // self.columns) * self.square, np.zeros(k.size)], axis=1)


@dataclass(frozen=True)
class DetectionOptions:
    """How board corners are found.

    max_detect_side: the search runs on a copy downscaled so its longer side is at most this many
        pixels (faster on large frames), then at full resolution if that fails; ``None``: full
        resolution only. Corners are always refined at full resolution.
    subpix_half_window: ``cv2.cornerSubPix`` half window (pixels); ``None``: 0.3 x the smallest
        spacing between neighbouring corners, clamped to 2..11 (a window must not reach the next corner).
    thorough: where the fast search finds nothing, search again without OpenCV's fast check and
        then on a copy upscaled 2x (boards whose squares are a few pixels; slower on images without
        a board). :func:`extrinsics_from_board` searches thoroughly by default.
    """

    max_detect_side: int | None = 1000
    subpix_half_window: int | None = None
    thorough: bool = False


@dataclass(frozen=True)
class IntrinsicsOptions:
    """Lens model and outlier rule for :func:`calibrate_intrinsics`.

    fix_k3: keep ``k3 = 0`` (default: a handful of views does not determine it and it trades off with
        k1, k2). rational_model: fit ``k4..k6`` too (then ``k3`` is free). zero_tangent: ``p1 = p2 = 0``.
    outlier_factor, outlier_floor_px, min_images: the drop rule in the module docstring.
    """

    fix_k3: bool = True
    rational_model: bool = False
    zero_tangent: bool = False
    outlier_factor: float = 2.0
    outlier_floor_px: float = 0.5
    min_images: int = 3

    def __post_init__(self) -> None:
        check_positive(self.outlier_factor, "outlier_factor")
        if self.outlier_floor_px < 0:
            raise ValueError(f"outlier_floor_px: expected >= 0, got {self.outlier_floor_px!r}")
        check_int(self.min_images, "min_images", 2)

    @property
    def flags(self) -> int:
        f = 0
        if self.rational_model:
            f |= cv2.CALIB_RATIONAL_MODEL
        elif self.fix_k3:
            f |= cv2.CALIB_FIX_K3
        if self.zero_tangent:
            f |= cv2.CALIB_ZERO_TANGENT_DIST
        return f


@dataclass(frozen=True)
class DroppedImage:
    """An outlier view: its name, its RMS (px) when dropped, the limit it exceeded (px) and the round."""

    name: str
    rms_px: float
    limit_px: float
    round: int


@dataclass(frozen=True)
class IntrinsicsResult:
    """Result of an intrinsic calibration.

    K (3, 3), dist (5 or 8,), width/height (pixels): the fitted camera. rms_px: RMS reprojection error
    over all corners of the kept views (OpenCV's ``retval``). per_image_rms_px: RMS per kept view, final
    fit. dropped: outlier views in the order they were dropped. undetected: views where no board was
    found. std_px: standard deviations of fx, fy, cx, cy from ``calibrateCameraExtended`` (optimistic:
    they assume the model is right). board_poses: per kept view ``(R_CB, t_CB)``, board -> camera.
    corners: the detected corners (n_corners, 2) of every view where the board was found (kept or dropped).
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    rms_px: float
    per_image_rms_px: dict[str, float]
    dropped: tuple[DroppedImage, ...] = ()
    undetected: tuple[str, ...] = ()
    std_px: dict[str, float] = field(default_factory=dict)
    board_poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    corners: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def used(self) -> tuple[str, ...]:
        return tuple(self.per_image_rms_px)

    def camera(self, name: str, R_CW=None, t_CW=None, fps: float | None = None) -> Camera:
        """A :class:`Camera` with these intrinsics (at the world origin unless a pose is given)."""
        return Camera(name, self.width, self.height, self.K, self.dist,
                      np.eye(3) if R_CW is None else R_CW, np.zeros(3) if t_CW is None else t_CW, fps)

    def summary(self) -> dict:
        """Plain-Python summary (JSON-able): focal lengths, principal point, RMS, per-view errors, drops."""
        return {
            "image_size": [self.width, self.height],
            "rms_px": self.rms_px,
            "fx": float(self.K[0, 0]), "fy": float(self.K[1, 1]), "cx": float(self.K[0, 2]), "cy": float(self.K[1, 2]),
            "dist": self.dist.tolist(),
            "std_px": dict(self.std_px),
            "per_image_rms_px": dict(self.per_image_rms_px),
            "dropped": [{"name": d.name, "rms_px": d.rms_px, "limit_px": d.limit_px, "round": d.round}
                        for d in self.dropped],
            "undetected": list(self.undetected),
        }


# ============================================================================ inputs
def collect_images(spec) -> list[Path]:
    """Image files named by ``spec``: a folder (its images, sorted), a glob pattern, or one file.

    Raises ValueError if nothing matches.
    """
    s = os.fspath(spec)
    p = Path(s)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS)
        if not files:
            raise ValueError(f"images: folder {p} has no image files ({', '.join(IMAGE_EXTENSIONS)})")
        return files
    if p.is_file():
        return [p]
    if glob.has_magic(s):
        files = sorted(Path(f) for f in glob.glob(s) if Path(f).is_file())
        if not files:
            raise ValueError(f"images: pattern {s!r} matches no files")
        return files
    raise ValueError(f"images: {s!r} is neither a folder, a file nor a glob pattern that matches anything")


def is_video(path) -> bool:
    """True if ``path`` has a video file extension (frames are then read with :func:`read_video_frames`)."""
    return Path(path).suffix.lower() in _VIDEO_EXTENSIONS


def read_video_frames(path, every_s: float = 1.0, max_frames: int | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Yield ``(name, grey image)`` for one frame every ``every_s`` seconds of a video (first frame included).

    Names are ``"<file>@<frame index>"``. Raises ValueError if the video cannot be opened.
    """
    every_s = check_positive(every_s, "every_s")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: cannot open video")
    try:
        fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
        step = max(1, int(round(every_s * fps))) if fps > 0 else 1
        i = n = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            if i % step == 0:
                yield f"{Path(path).name}@{i}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                n += 1
                if max_frames is not None and n >= max_frames:
                    break
            i += 1
    finally:
        cap.release()


def _grey(image, name: str) -> np.ndarray:
    if isinstance(image, (str, os.PathLike)):
        img = cv2.imread(os.fspath(image), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f"{image}: cannot read image (missing file or unknown format)")
        return img
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"{name}: expected a grey (H, W) or BGR (H, W, 3) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.max(initial=0) <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


# ============================================================================ detection
def _subpix_half_window(corners: np.ndarray, board: Checkerboard) -> int:
    g = corners.reshape(board.rows, board.columns, 2)
    d = min(np.linalg.norm(np.diff(g, axis=1), axis=-1).min(), np.linalg.norm(np.diff(g, axis=0), axis=-1).min())
    return int(np.clip(round(0.3 * d), 2, 11))


def detect_checkerboard(image, board: Checkerboard, options: DetectionOptions | None = None) -> np.ndarray | None:
    """Inner corners of ``board`` in ``image`` (grey or BGR array, or a path) -> (n_corners, 2) pixels, or None.

    Corners are in OpenCV's detection order (matching :meth:`Checkerboard.object_points`) and refined
    to sub-pixel accuracy at full resolution.
    """
    opts = options or DetectionOptions()
    grey = _grey(image, "image")
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    corners = None
    long_side = max(grey.shape)
    if opts.max_detect_side is not None and long_side > opts.max_detect_side:
        s = opts.max_detect_side / long_side
        small = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        ok, c = cv2.findChessboardCorners(small, board.pattern_size, flags=flags)
        if ok:
            # resize maps pixel centres as u' = (u + 0.5) s - 0.5
            sx = small.shape[1] / grey.shape[1]
            sy = small.shape[0] / grey.shape[0]
            corners = ((c.reshape(-1, 2) + 0.5) / [sx, sy] - 0.5).astype(np.float32)
    if corners is None:
        ok, c = cv2.findChessboardCorners(grey, board.pattern_size, flags=flags)
        if ok:
            corners = c.reshape(-1, 2).astype(np.float32)
    if corners is None and opts.thorough:
        # small or oblique boards (a floor board a few metres away): the fast check rejects some,
        # and squares of a few pixels are found on a copy upscaled 2x
        slow = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, c = cv2.findChessboardCorners(grey, board.pattern_size, flags=slow)
        if ok:
            corners = c.reshape(-1, 2).astype(np.float32)
        elif long_side <= 2000:
            big = cv2.resize(grey, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_CUBIC)
            ok, c = cv2.findChessboardCorners(big, board.pattern_size, flags=slow)
            if ok:
                corners = ((c.reshape(-1, 2) + 0.5) / 2.0 - 0.5).astype(np.float32)
    if corners is None:
        return None
    half = opts.subpix_half_window or _subpix_half_window(corners, board)
    refined = cv2.cornerSubPix(grey, corners.reshape(-1, 1, 2), (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return refined.reshape(-1, 2).astype(np.float64)


def canonical_corner_order(image, corners, board: Checkerboard) -> np.ndarray:
    """``corners`` (n_corners, 2) of ``board`` detected in ``image``, listed in one order whatever
    the detector chose: as seen from the board's front (the side its ``z = x cross y`` points to)
    and starting at the corner next to the dark end square, so that :meth:`Checkerboard.object_points`
    describes them.

    Why: ``cv2.findChessboardCorners`` lists a board's corners from any of its four corners, in
    either handedness. Intrinsics do not care, but cameras that see one floor board from different
    sides would each put the world frame elsewhere. Two fixes, in this order: the rows are reversed
    where the listed x and y directions turn the wrong way for a view from the front (a half turn
    about x); then the whole list is reversed (a half turn about z) where the square diagonally
    outside the first corner is the light one. The second needs a board whose inner corner counts
    have an odd sum (4 x 7, 5 x 6, ...: its two end squares have opposite colours); a symmetric
    board (even sum) gets the first fix only and cannot set a world frame shared by several cameras.

    Convention: the dark end square sits at board coordinates ``(-square / 2, -square / 2)``; image
    y points down, so from the front the listed x direction turns clockwise onto y (negative 2D
    cross product)."""
    c = check_vectors(corners, "corners", dim=2)
    if c.shape != (board.n_corners, 2):
        raise ValueError(f"corners: expected ({board.n_corners}, 2) corners of a {board.columns}x{board.rows} board, "
                         f"got {c.shape}")
    g = c.reshape(board.rows, board.columns, 2)
    a, b = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
    if a[0] * b[1] - a[1] * b[0] > 0:  # seen as from the back: a half turn about x
        g = g[::-1]
    if (board.columns + board.rows) % 2 == 0:
        return g.reshape(-1, 2).copy()
    grey = _grey(image, "image").astype(np.float32)

    def end_square(k0, along_row, along_col) -> float:
        p = k0 + 0.5 * (k0 - along_row) + 0.5 * (k0 - along_col)  # the end square's centre
        half = max(1, int(0.15 * min(float(np.linalg.norm(k0 - along_row)), float(np.linalg.norm(k0 - along_col)))))
        patch = cv2.getRectSubPix(grey, (2 * half + 1, 2 * half + 1), (float(p[0]), float(p[1])))
        return float(patch.mean())

    first = end_square(g[0, 0], g[0, 1], g[1, 0])
    last = end_square(g[-1, -1], g[-1, -2], g[-2, -1])
    out = g.reshape(-1, 2)
    return (out if first <= last else out[::-1]).copy()


# ============================================================================ intrinsics
def _fit(obj: np.ndarray, corners: list[np.ndarray], size: tuple[int, int], flags: int):
    objs = [obj.astype(np.float32)] * len(corners)
    imgs = [c.reshape(-1, 1, 2).astype(np.float32) for c in corners]
    rms, K, dist, rvecs, tvecs, std_i, _std_e, per_view = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
        objs, imgs, size, None, None, flags=flags, criteria=_CALIB_CRITERIA)  # (the stubs do not allow the Nones)
    return float(rms), K, dist.reshape(-1), rvecs, tvecs, std_i.reshape(-1), per_view.reshape(-1)


def calibrate_intrinsics_from_corners(corners: Mapping[str, np.ndarray | None], board: Checkerboard,
                                      image_size: tuple[int, int],
                                      options: IntrinsicsOptions | None = None) -> IntrinsicsResult:
    """Intrinsics from detected corners: ``{view name: (n_corners, 2) pixels or None (not detected)}``.

    image_size: ``(width, height)``. Applies the outlier rule of the module docstring. Raises
    ValueError if fewer than ``options.min_images`` views have corners.
    """
    opts = options or IntrinsicsOptions()
    w, h = (int(v) for v in image_size)
    if w <= 0 or h <= 0:
        raise ValueError(f"image_size: expected positive (width, height), got {image_size!r}")
    undetected = tuple(n for n, c in corners.items() if c is None)
    kept: dict[str, np.ndarray] = {}
    for n, c in corners.items():
        if c is None:
            continue
        c = check_vectors(c, f"corners[{n!r}]", dim=2)
        if c.shape != (board.n_corners, 2):
            raise ValueError(f"corners[{n!r}]: expected shape ({board.n_corners}, 2) for a {board.columns}x{board.rows} "
                             f"board, got {c.shape}")
        kept[n] = c
    if len(kept) < opts.min_images:
        raise ValueError(f"calibrate_intrinsics: the board ({board.columns}x{board.rows} inner corners) was found in "
                         f"{len(kept)} of {len(corners)} views, at least {opts.min_images} are needed"
                         + (f"; not found in: {list(undetected)}" if undetected else ""))
    obj = board.object_points()
    dropped: list[DroppedImage] = []
    rnd = 0
    while True:
        names = list(kept)
        rms, K, dist, rvecs, tvecs, std, per_view = _fit(obj, [kept[n] for n in names], (w, h), opts.flags)
        worst = int(np.argmax(per_view))
        limit = max(opts.outlier_factor * float(np.median(per_view)), opts.outlier_floor_px)
        if per_view[worst] <= limit or len(kept) <= opts.min_images:
            if per_view[worst] > limit:
                log.warning("view %r has RMS %.3f px > %.3f px but only %d views are left; kept", names[worst],
                            per_view[worst], limit, len(kept))
            break
        rnd += 1
        log.info("dropping view %r: RMS %.3f px > limit %.3f px (round %d)", names[worst], per_view[worst], limit, rnd)
        dropped.append(DroppedImage(names[worst], float(per_view[worst]), float(limit), rnd))
        del kept[names[worst]]
    n_dist = 8 if opts.rational_model else 5
    dist = np.concatenate([dist, np.zeros(max(0, n_dist - dist.size))])[:n_dist]
    poses = {n: (cv2.Rodrigues(r)[0], t.reshape(3).astype(np.float64)) for n, r, t in zip(names, rvecs, tvecs)}
    return IntrinsicsResult(
        K=K.astype(np.float64), dist=dist.astype(np.float64), width=w, height=h, rms_px=rms,
        per_image_rms_px={n: float(e) for n, e in zip(names, per_view)},
        dropped=tuple(dropped), undetected=undetected,
        std_px={k: float(v) for k, v in zip(("fx", "fy", "cx", "cy"), std[:4])},
        board_poses=poses,
        corners={n: c for n, c in corners.items() if c is not None},
    )


def view_reprojection_rms(camera: Camera, corners: Mapping[str, np.ndarray], board: Checkerboard) -> dict[str, float]:
    """RMS reprojection error (px) per view for *fixed* intrinsics (``camera.K``, ``camera.dist``).

    Each view's board pose is fitted by :func:`extrinsics_from_points`; only the intrinsics are held.
    Use it to ask how well another calibration (e.g. a reference system's) explains these views.
    """
    obj = board.object_points()
    return {n: extrinsics_from_points(obj, c, camera).rms_px for n, c in corners.items()}


def calibrate_intrinsics(images: Sequence, board: Checkerboard, *, names: Sequence[str] | None = None,
                         options: IntrinsicsOptions | None = None,
                         detection: DetectionOptions | None = None) -> IntrinsicsResult:
    """Intrinsics from checkerboard views.

    images: image paths, or grey/BGR arrays, or ``(name, array)`` pairs (e.g. from
    :func:`read_video_frames`); all must have the same size. names: view names (default: file names,
    or ``view_<i>``). See :func:`calibrate_intrinsics_from_corners` for the fit and outlier rule.
    """
    items = list(images)
    if not items:
        raise ValueError("images: expected at least one image, got none")
    if names is not None and len(names) != len(items):
        raise ValueError(f"names: expected {len(items)} names (one per image), got {len(names)}")
    corners: dict[str, np.ndarray | None] = {}
    size = None
    for i, item in enumerate(items):
        if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            name, img = item
        else:
            img = item
            name = Path(os.fspath(item)).name if isinstance(item, (str, os.PathLike)) else f"view_{i}"
        if names is not None:
            name = names[i]
        if name in corners:
            raise ValueError(f"images: view name {name!r} appears twice; give unique names")
        grey = _grey(img, name)
        s = (grey.shape[1], grey.shape[0])
        if size is None:
            size = s
        elif s != size:
            raise ValueError(f"images: {name!r} is {s[0]}x{s[1]} but the first view is {size[0]}x{size[1]}; "
                             "all views of one camera must have the same size")
        corners[name] = detect_checkerboard(grey, board, detection)
        log.debug("%s: board %s", name, "found" if corners[name] is not None else "not found")
    assert size is not None  # items is not empty
    return calibrate_intrinsics_from_corners(corners, board, size, options)


# ============================================================================ extrinsics
@dataclass(frozen=True)
class ExtrinsicsResult:
    """World -> camera pose from 2D-3D correspondences.

    R_CW (3, 3), t_CW (3,) metres; rms_px: RMS reprojection error; residuals_px (N,): per point.
    T_WB (4, 4): for a board, the board pose in the world that was used (identity or the x flip).
    """

    R_CW: np.ndarray
    t_CW: np.ndarray
    rms_px: float
    residuals_px: np.ndarray
    T_WB: np.ndarray | None = None

    def apply(self, camera: Camera) -> Camera:
        """``camera`` (its intrinsics) at this pose."""
        return camera.with_pose(self.R_CW, self.t_CW)


def _coplanar(P: np.ndarray) -> bool:
    c = P - P.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return s[2] <= 1e-6 * max(s[0], 1e-300)


def extrinsics_from_points(points_W, uv, camera: Camera, *, refine: bool = True) -> ExtrinsicsResult:
    """Camera pose from scene points of known world coordinates and their pixels.

    points_W: (N, 3) metres in W; uv: (N, 2) distorted pixels; ``camera`` gives ``K`` and ``dist``
    (its pose is ignored). N >= 4 (for non-coplanar points N >= 6 is advisable). Solved by
    ``cv2.solvePnP`` (IPPE for coplanar points, SQPnP otherwise), then ``cv2.solvePnPRefineLM``.
    Raises ValueError for too few points, degenerate (collinear) points, or a solution that puts
    points behind the camera.
    """
    P = check_vectors(points_W, "points_W")
    q = check_vectors(uv, "uv", dim=2)
    if P.ndim != 2 or q.ndim != 2 or P.shape[0] != q.shape[0]:
        raise ValueError(f"points_W and uv: expected (N, 3) and (N, 2) with the same N, got {P.shape} and {q.shape}")
    n = P.shape[0]
    if n < 4:
        raise ValueError(f"points_W: expected at least 4 correspondences for a camera pose, got {n}")
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    if s[1] <= 1e-6 * max(s[0], 1e-300):
        raise ValueError("points_W: the points are (nearly) collinear; the camera pose is not determined")
    obj = np.ascontiguousarray(P).reshape(-1, 1, 3)
    img = np.ascontiguousarray(q).reshape(-1, 1, 2)
    method = cv2.SOLVEPNP_IPPE if _coplanar(P) else cv2.SOLVEPNP_SQPNP
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=method)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ValueError("extrinsics_from_points: cv2.solvePnP found no pose for these correspondences")
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rvec, tvec)
    R_CW = cv2.Rodrigues(rvec)[0]
    t_CW = tvec.reshape(3).astype(np.float64)
    depth = P @ R_CW[2] + t_CW[2]
    if np.any(depth <= 0):
        raise ValueError(f"extrinsics_from_points: the solution puts {int(np.sum(depth <= 0))} of {n} points behind "
                         "the camera; check the correspondences")
    cam = camera.with_pose(R_CW, t_CW)
    res = np.linalg.norm(cam.project(P) - q, axis=-1)
    return ExtrinsicsResult(R_CW=cam.R_CW, t_CW=cam.t_CW, rms_px=float(np.sqrt(np.mean(res**2))), residuals_px=res)


def extrinsics_from_board(image_or_corners, board: Checkerboard, camera: Camera, *, T_WB=None,
                          detection: DetectionOptions | None = None) -> ExtrinsicsResult:
    """Camera pose with the world frame set by a checkerboard.

    image_or_corners: an image (array or path) or its detected corners (n_corners, 2).
    T_WB: (4, 4) board pose in the world. Default: the world is the board frame (origin at the first
    corner, x along the rows; from an image, the corner next to the dark end square,
    :func:`canonical_corner_order`), turned half a turn about its x axis if needed so that the camera is on
    the +z side; for a board lying on the floor this makes ``W`` Z-up with the cameras above it.
    For a board standing upright, give ``T_WB`` (the board's axes are then not the world's).
    """
    arr = None if isinstance(image_or_corners, (str, os.PathLike)) else np.asarray(image_or_corners)
    corners: np.ndarray | None
    if arr is not None and arr.ndim == 2 and arr.shape == (board.n_corners, 2) and arr.dtype.kind == "f":
        corners = check_vectors(arr, "corners", dim=2)
    else:
        corners = detect_checkerboard(image_or_corners, board, detection or DetectionOptions(thorough=True))
        if corners is None:
            raise ValueError(f"extrinsics_from_board: no {board.columns}x{board.rows} board found in the image")
        # the same board corner is the origin in every camera that sees it
        corners = canonical_corner_order(image_or_corners, corners, board)
    obj_B = board.object_points()
    if T_WB is None:
        res = extrinsics_from_points(obj_B, corners, camera)
        centre_B = -res.R_CW.T @ res.t_CW
        T = np.eye(4)
        if centre_B[2] < 0:
            T[:3, :3] = rot_x(math.pi)
    else:
        T = check_matrices(T_WB, "T_WB", dim=4)
        if T.shape != (4, 4) or not bool(is_rotation_matrix(T[:3, :3], tol=1e-6)) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("T_WB: expected a (4, 4) rigid transform [[R, t], [0, 1]]")
    obj_W = obj_B @ T[:3, :3].T + T[:3, 3]
    res = extrinsics_from_points(obj_W, corners, camera)
    return ExtrinsicsResult(res.R_CW, res.t_CW, res.rms_px, res.residuals_px, T_WB=T)
