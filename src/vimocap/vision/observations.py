"""Image observations for tracking: foreground masks, edge distance maps and 2D keypoints at a
working resolution (docs/design.md §6).

Masks come either from files (a folder of PNGs per camera, one per frame, named by frame number:
``000000.png``...; any non-zero value of a 0/1 mask, or >= 128 of a 0/255 mask, is foreground)
or from OpenCV background subtraction (``cv2.createBackgroundSubtractorMOG2``) over the decoded
video (:func:`background_masks`).

Working resolution: every image is resized to one working size ``(w, h)`` shared by all cameras
(the energy kernel stacks the cameras), by ``cv2.resize(..., INTER_AREA)`` of the 0/1 mask as
float and a threshold at 0.5; the matching camera is ``camera.resized(w, h)`` (which follows
OpenCV's pixel-centre convention and allows a different scale per axis and per camera).

Image vs calibration size: where a video is narrower than its calibration (the Pose2Sim demo:
cam01/cam02 are 1080 px wide, the calibration says 1088), the image is taken to be a crop of the
calibrated sensor: ``align="left"`` (its column 0 is the sensor's column 0) or ``"center"``
(equal margins); :func:`crop_camera` makes the camera of that crop and :func:`choose_alignment`
picks the alignment that reprojects triangulated keypoints best. An image of the calibration's
aspect ratio at another size (half-size masks) is the image resized: the camera is rescaled, with
a warning; any other size is refused (:func:`image_fit`).

Edges: :func:`edge_distance` runs ``cv2.Canny`` on the working-resolution mask (``edges="mask"``:
the silhouette's own contour, robust to clothing texture) or on the grey video frame resized to
the working size (``edges="image"``: all image edges, as in the paper, needs the videos), then
``cv2.distanceTransform`` (exact L2, ``DIST_MASK_PRECISE``) of the non-edge pixels: the distance in
working pixels to the nearest edge pixel.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vimocap._validate import check_choice
from vimocap.vision.camera import Camera, intrinsic_matrix, triangulate
from vimocap.vision.energy import FrameObservation
from vimocap.vision.keypoints import KeypointMapping, KeypointTrack, to_working_pixels
from vimocap.vision.video import read_video_frames

log = logging.getLogger(__name__)

__all__ = [
    "ALIGNMENTS",
    "BackgroundConfig",
    "ObservationConfig",
    "ObservationSet",
    "crop_camera",
    "fit_camera_to_image",
    "image_fit",
    "choose_alignment",
    "working_cameras",
    "mask_files",
    "read_mask",
    "keep_largest_component",
    "resize_mask",
    "edge_distance",
    "read_video_frames",
    "background_masks",
    "iter_observations",
    "load_observations",
]

ALIGNMENTS = ("left", "center")
_NUMBER = re.compile(r"(\d+)$")


# ---------------------------------------------------------------------------------------------- cameras
def crop_camera(camera: Camera, width: int, height: int, left: float = 0.0, top: float = 0.0) -> Camera:
    """The camera of the sub-image ``width`` x ``height`` whose pixel (0, 0) is the calibrated
    image's pixel ``(left, top)`` (negative: the image extends beyond the calibrated one).
    Only the principal point moves: ``cx' = cx - left``, ``cy' = cy - top``."""
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: expected a vimocap.vision.Camera, got {type(camera).__name__}")
    K = intrinsic_matrix(camera.fx, camera.fy, camera.cx - float(left), camera.cy - float(top))
    return dataclasses.replace(camera, width=width, height=height, K=K)


#: Pixels by which an image may be narrower or lower than its calibration and be a crop of the
#: calibrated sensor (a codec pads to a multiple of 16: the Pose2Sim demo's 1080 of 1088 px).
CROP_MAX_PX = 16


def image_fit(camera: Camera, image_size: tuple[int, int]) -> str:
    """How an image of ``image_size`` (w, h) pixels relates to ``camera``'s calibrated size (W, H):
    ``"same"``; ``"crop"`` (each side at most :data:`CROP_MAX_PX` smaller: a crop of the sensor);
    ``"rescale"`` (the same aspect ratio, to a pixel: the sensor's image resized). Anything else
    raises ValueError naming the camera and both sizes (a calibration of another camera mode)."""
    W, H = camera.size
    w, h = int(image_size[0]), int(image_size[1])
    if (w, h) == (W, H):
        return "same"
    if 0 <= W - w <= CROP_MAX_PX and 0 <= H - h <= CROP_MAX_PX:
        return "crop"
    if abs(h - H * w / W) <= 1.0 and abs(w - W * h / H) <= 1.0:
        return "rescale"
    raise ValueError(f"camera {camera.name!r}: the images are {w}x{h} px but its calibration is {W}x{H} px: "
                     f"neither a crop (at most {CROP_MAX_PX} px smaller) nor a resized image (the same aspect "
                     f"ratio); calibrate the camera at the size of its video")


def fit_camera_to_image(camera: Camera, image_size: tuple[int, int], align: str = "left") -> Camera:
    """The camera for an image of ``image_size`` (w, h) taken from ``camera``'s calibrated sensor.

    Same size: the camera itself. A crop (:func:`image_fit`): :func:`crop_camera` aligned at the
    top-left corner (``"left"``) or centred (``"center"``: margins ``(W - w) / 2``, ``(H - h) / 2``).
    A resized image (the same aspect ratio): ``camera.resized(w, h)`` (``align`` does not apply).
    Any other size raises ValueError naming the camera and both sizes.
    """
    check_choice(align, "align", ALIGNMENTS)
    w, h = int(image_size[0]), int(image_size[1])
    fit = image_fit(camera, (w, h))
    if fit == "same":
        return camera
    if fit == "rescale":
        return camera.resized(w, h)
    if align == "left":
        return crop_camera(camera, w, h, 0.0, 0.0)
    return crop_camera(camera, w, h, 0.5 * (camera.width - w), 0.5 * (camera.height - h))


def choose_alignment(cameras: Sequence[Camera], image_sizes: Sequence[tuple[int, int]],
                     keypoints: Sequence[np.ndarray], *, min_confidence: float = 0.5) -> tuple[list[str], dict]:
    """Pick per camera the alignment of image and calibration that reprojects keypoints best.

    cameras: the calibrated cameras (C); image_sizes: (C,) (w, h) of their videos; keypoints: per
    sample frame a (C, L, 3) array of keypoints in image pixels (any landmark set). Every
    combination of alignments of the cameras whose size differs is tried: the landmarks seen with
    confidence >= ``min_confidence`` in at least 3 views are triangulated (DLT) and the score is the
    median reprojection error (pixels) over views and points. Returns (alignment per camera,
    {combination as text: score}); cameras whose size matches get ``"left"`` (no crop).
    """
    cams = list(cameras)
    if len(image_sizes) != len(cams):
        raise ValueError(f"image_sizes: expected {len(cams)} sizes, got {len(image_sizes)}")
    odd = [i for i, c in enumerate(cams) if tuple(image_sizes[i]) != c.size]
    scores: dict[str, float] = {}
    best, best_score = ["left"] * len(cams), np.inf
    for combo in itertools.product(ALIGNMENTS, repeat=len(odd)):
        align = ["left"] * len(cams)
        for i, a in zip(odd, combo):
            align[i] = a
        fitted = [fit_camera_to_image(c, image_sizes[i], align[i]) for i, c in enumerate(cams)]
        errs = []
        for kp in keypoints:
            kp = np.asarray(kp, dtype=np.float64)
            if kp.ndim != 3 or kp.shape[0] != len(cams) or kp.shape[2] != 3:
                raise ValueError(f"keypoints: expected per frame ({len(cams)}, L, 3), got {kp.shape}")
            good = kp[..., 2] >= min_confidence
            use = good.sum(axis=0) >= 3
            if not use.any():
                continue
            uv = np.where(good[..., None], kp[..., :2], np.nan)[:, use]
            X = triangulate(fitted, np.moveaxis(uv, 0, 1))
            for c, cam in enumerate(fitted):
                e = np.linalg.norm(cam.project(X) - uv[c], axis=-1)
                errs.append(e[np.isfinite(e)])
        score = float(np.median(np.concatenate(errs))) if errs and sum(e.size for e in errs) else np.inf
        key = ",".join(f"{cams[i].name}={a}" for i, a in zip(odd, combo)) or "all sizes match"
        scores[key] = score
        if score < best_score:
            best, best_score = align, score
    log.info("image/calibration alignment: median reprojection error (px) per choice %s; chose %s", scores,
             {cams[i].name: best[i] for i in odd})
    return best, scores


def working_cameras(cameras: Sequence[Camera], image_sizes: Sequence[tuple[int, int]], working_size: tuple[int, int],
                    align: str | Sequence[str] = "left") -> list[Camera]:
    """Cameras at the working resolution: fitted to each video's size (:func:`fit_camera_to_image`),
    then ``resized(*working_size)``."""
    cams = list(cameras)
    aligns = [align] * len(cams) if isinstance(align, str) else list(align)
    if len(image_sizes) != len(cams) or len(aligns) != len(cams):
        raise ValueError(f"image_sizes, align: expected {len(cams)} entries each, got {len(image_sizes)}, "
                         f"{len(aligns)}")
    w, h = _size(working_size, "working_size")
    for c, size in zip(cams, image_sizes):
        if image_fit(c, size) == "rescale":
            log.warning("camera %r: the images are %dx%d px, its calibration %dx%d px (the same aspect ratio): "
                        "the calibration is rescaled to the images", c.name, int(size[0]), int(size[1]), *c.size)
    return [fit_camera_to_image(c, image_sizes[i], aligns[i]).resized(w, h) for i, c in enumerate(cams)]


def _size(value, name: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (width, height) in pixels, got {value!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"{name}: expected positive (width, height), got {value!r}")
    return w, h


# ---------------------------------------------------------------------------------------------- masks
def _frame_number(p: Path) -> int:
    m = _NUMBER.search(p.stem)
    if m is None:
        raise ValueError(f"{p}: expected the file name to end in a frame number (e.g. 000012.png)")
    return int(m.group(1))


def mask_files(folder) -> list[Path]:
    """PNG files of ``folder`` sorted by the frame number ending their stem (``000012.png`` -> 12)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: expected a folder of mask PNGs, not found")
    items = []
    for p in folder.glob("*.png"):
        items.append((_frame_number(p), p))
    if not items:
        raise ValueError(f"{folder}: no .png masks")
    items.sort()
    nums = [n for n, _ in items]
    if len(set(nums)) != len(nums):
        raise ValueError(f"{folder}: two mask files share a frame number")
    return [p for _, p in items]


def read_mask(path) -> np.ndarray:
    """A mask image -> (H, W) uint8 with 1 = foreground (values > 0 of a 0/1 image, else above half the
    dtype's range: >= 128 for 8 bit)."""
    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{path}: cannot read as an image")
    if img.ndim == 3:
        img = img[..., 0] if img.shape[2] in (1, 2) else cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
    # the stubs cannot tell that issubdtype makes the dtype an integer one
    full = float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else 1.0  # type: ignore[type-var]
    thr = 0 if img.max() <= 1 else 0.5 * full
    return (img > thr).astype(np.uint8)


def keep_largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected foreground component of a 0/1 mask (H, W) (an empty mask stays empty)."""
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats((m > 0).astype(np.uint8), connectivity=8)
    if n <= 2:
        return (m > 0).astype(np.uint8)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return (labels == k).astype(np.uint8)


def resize_mask(mask: np.ndarray, working_size: tuple[int, int], *, largest_component: bool = False) -> np.ndarray:
    """0/1 mask (H, W) -> (h, w) 0/1 at ``working_size`` (w, h): area-average (INTER_AREA), then >= 0.5.

    largest_component: keep only the working pixels of the largest foreground blob. The blobs are
    the 8-connected components of the working pixels that hold *any* foreground (a fraction > 0):
    that map keeps every full-resolution blob connected (a thin limb never breaks off), at the cost
    of merging blobs closer than about one working pixel; the largest is the one with the most
    full-resolution foreground. Much cheaper than :func:`keep_largest_component` at full size.
    """
    w, h = _size(working_size, "working_size")
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask: expected (H, W), got {m.shape}")
    frac: np.ndarray = (m > 0).astype(np.float32)
    if m.shape != (h, w):
        frac = cv2.resize(frac, (w, h), interpolation=cv2.INTER_AREA)
    small = (frac >= 0.5).astype(np.uint8)
    if largest_component:
        n, labels = cv2.connectedComponents((frac > 1e-6).astype(np.uint8), connectivity=8)
        if n > 2:
            area = np.bincount(labels.ravel(), weights=frac.ravel().astype(np.float64), minlength=n)
            small &= (labels == 1 + int(np.argmax(area[1:]))).astype(np.uint8)
    return small


def edge_distance(image: np.ndarray, *, low: float = 50.0, high: float = 150.0) -> np.ndarray:
    """Distance transform (H, W) float32 in pixels to the nearest Canny edge of ``image``.

    image: a 0/1 mask (scaled to 0/255 first) or an 8-bit grey image, at the working resolution.
    An image without edges gives the image diagonal everywhere.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image: expected (H, W) mask or grey image, got {img.shape}")
    if img.dtype != np.uint8 or img.max() <= 1:
        img = np.where(img > 0, 255, 0).astype(np.uint8) if img.max() <= 1 else np.clip(img, 0, 255).astype(np.uint8)
    edges = cv2.Canny(img, low, high)
    if not edges.any():
        return np.full(img.shape, float(np.hypot(*img.shape)), dtype=np.float32)
    # scipy's exact EDT: OpenCV's DIST_MASK_PRECISE differs by an ulp from call to call, which
    # would make tracking runs (and resumed checkpoints) not bit-for-bit reproducible
    from scipy.ndimage import distance_transform_edt

    return distance_transform_edt(edges == 0).astype(np.float32)


@dataclass(frozen=True)
class BackgroundConfig:
    """Options of :func:`background_masks` (OpenCV MOG2).

    history, var_threshold, detect_shadows: MOG2's parameters (shadows, value 127, count as
    background). learning_rate: MOG2's for the frames that yield masks (-1: automatic, 1/history,
    which soon absorbs a subject that moves little, e.g. on a treadmill; the default 0.002 keeps
    a still subject in the foreground for a few hundred frames). prime_frames: frames fed with learning
    before any mask is produced (a clip that starts with the subject in view should be primed on
    frames where the subject has moved, or on an empty-room clip via ``background``).
    open_px / close_px: morphological opening / closing kernel sizes (0: none), at the decoded
    resolution. largest_component: keep only the largest blob.
    """

    history: int = 200
    var_threshold: float = 16.0
    detect_shadows: bool = True
    learning_rate: float = 0.002
    prime_frames: int = 0
    open_px: int = 3
    close_px: int = 7
    largest_component: bool = True

    def __post_init__(self) -> None:
        if (self.history < 1 or self.var_threshold <= 0 or self.prime_frames < 0 or self.open_px < 0
                or self.close_px < 0):
            raise ValueError(f"BackgroundConfig: expected history >= 1, var_threshold > 0 and non-negative "
                             f"prime_frames/open_px/close_px, got {self}")


def background_masks(frames: Iterable[np.ndarray], config: BackgroundConfig = BackgroundConfig(), *,
                     background: Iterable[np.ndarray] | None = None) -> Iterator[np.ndarray]:
    """Foreground masks (H, W) uint8 0/1, one per frame, by MOG2 background subtraction.

    frames: BGR or grey frames in order. background: optional frames of the empty scene, learnt
    first. The first ``config.prime_frames`` frames are learnt too and still yield masks.
    """
    sub = cv2.createBackgroundSubtractorMOG2(history=config.history, varThreshold=config.var_threshold,
                                             detectShadows=config.detect_shadows)
    if background is not None:
        for img in background:
            sub.apply(img, learningRate=-1)
    if config.prime_frames:
        frames = list(frames)
        for img in frames[: config.prime_frames]:
            sub.apply(img, learningRate=-1)
    k_open = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (config.open_px, config.open_px)) if config.open_px else None
    k_close = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (config.close_px, config.close_px))
               if config.close_px else None)
    for img in frames:
        fg = sub.apply(img, learningRate=config.learning_rate)
        m = (fg == 255).astype(np.uint8)
        if k_open is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k_open)
        if k_close is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k_close)
        yield keep_largest_component(m) if config.largest_component else m


# ---------------------------------------------------------------------------------------------- observations
@dataclass(frozen=True)
class ObservationConfig:
    """working_size: (w, h) shared by all cameras. largest_component: keep only the largest blob of
    each mask (:func:`resize_mask`). edges: ``"mask"``, ``"image"`` (needs videos) or None (no chamfer
    term). canny_low/high: Canny thresholds. min_confidence: keypoints below it get confidence 0."""

    working_size: tuple[int, int]
    largest_component: bool = True
    edges: str | None = "mask"
    canny_low: float = 50.0
    canny_high: float = 150.0
    min_confidence: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "working_size", _size(self.working_size, "working_size"))
        if self.edges not in ("mask", "image", None):
            raise ValueError(f"edges: expected 'mask', 'image' or None, got {self.edges!r}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"min_confidence: expected in [0, 1], got {self.min_confidence}")


@dataclass
class ObservationSet:
    """cameras: (C) working-resolution cameras; frames: (T,) frame indices; observations: (T) per frame."""

    cameras: list[Camera]
    frames: np.ndarray
    observations: list[FrameObservation]

    def __len__(self) -> int:
        return len(self.observations)


def iter_observations(mask_dirs: Sequence, config: ObservationConfig, *, frames: Sequence[int] | None = None,
                      keypoints: Sequence[KeypointTrack] | None = None, mapping: KeypointMapping | None = None,
                      videos: Sequence | None = None) -> Iterator[tuple[int, FrameObservation]]:
    """Yield ``(frame, FrameObservation)`` at the working resolution for every requested frame.

    mask_dirs: per camera, a folder of frame-numbered PNG masks. frames: the frame numbers (default:
    those all cameras have). keypoints / mapping: per camera a :class:`KeypointTrack` (source-image
    pixels) and the mapping to model points; keypoints go to working pixels and below
    ``config.min_confidence`` to confidence 0. videos: per camera a video (for ``edges="image"``;
    frame ``i`` of the video is frame number ``i``).
    """
    files = [{_frame_number(p): p for p in mask_files(d)} for d in mask_dirs]
    C = len(files)
    if C == 0:
        raise ValueError("mask_dirs: expected at least one camera's mask folder")
    common = sorted(set.intersection(*(set(f) for f in files)))
    todo = common if frames is None else [int(f) for f in frames]
    for i, f_ in enumerate(files):
        missing = [f for f in todo if f not in f_]
        if missing:
            raise ValueError(f"{mask_dirs[i]}: no mask for frames {missing[:5]}")
    if keypoints is not None and (mapping is None or len(keypoints) != C):
        raise ValueError(f"keypoints: expected {C} KeypointTracks (one per camera) and a mapping")
    if config.edges == "image" and (videos is None or len(videos) != C):
        raise ValueError(f"videos: edges='image' needs one video per camera ({C})")
    W, H = config.working_size
    readers: list[_FrameCursor] = []
    if config.edges == "image" and videos is not None:  # one per camera: checked above
        readers = [_FrameCursor(v) for v in videos]
    for f in todo:
        masks = np.empty((C, H, W), dtype=np.uint8)
        dts = np.empty((C, H, W), dtype=np.float32)  # passed on only with config.edges
        kps = None
        for c in range(C):
            m = read_mask(files[c][f])
            size = (m.shape[1], m.shape[0])
            masks[c] = resize_mask(m, (W, H), largest_component=config.largest_component)
            if config.edges == "mask":
                dts[c] = edge_distance(masks[c], low=config.canny_low, high=config.canny_high)
            elif config.edges == "image":
                grey = readers[c].get(f)
                small = cv2.resize(grey, (W, H), interpolation=cv2.INTER_AREA)
                dts[c] = edge_distance(small, low=config.canny_low, high=config.canny_high)
            if keypoints is not None and mapping is not None:  # both or neither: checked above
                tr = keypoints[c]
                if tr.image_size is not None and tuple(tr.image_size) != size:
                    raise ValueError(f"{tr.source}: field 'image_size': {tr.image_size} but the masks in "
                                     f"{mask_dirs[c]} are {size}")
                k = to_working_pixels(mapping.apply(tr.at(f)), size, (W, H))
                k[k[:, 2] < config.min_confidence, 2] = 0.0
                if kps is None:
                    kps = np.zeros((C, len(mapping), 3))
                kps[c] = k
        yield f, FrameObservation(masks, dts if config.edges else None, kps)


class _FrameCursor:
    """Sequential grey-frame access to a video by frame number (forward only)."""

    def __init__(self, path) -> None:
        self.path = path
        self.it = read_video_frames(path, grey=True)
        self.next_index = 0
        self.last: np.ndarray | None = None

    def get(self, frame: int) -> np.ndarray:
        if frame < self.next_index - 1:
            self.it = read_video_frames(self.path, grey=True)
            self.next_index = 0
        while self.next_index <= frame:
            try:
                self.last = next(self.it)
            except StopIteration:
                raise ValueError(f"{self.path}: has no frame {frame} (ends at {self.next_index - 1})") from None
            self.next_index += 1
        assert self.last is not None  # frame >= 0 reads at least one frame after a (re)start
        return self.last


def load_observations(mask_dirs: Sequence, cameras: Sequence[Camera], config: ObservationConfig, *,
                      frames: Sequence[int] | None = None, keypoints: Sequence[KeypointTrack] | None = None,
                      mapping: KeypointMapping | None = None, videos: Sequence | None = None,
                      align: str | Sequence[str] = "left") -> ObservationSet:
    """All observations of :func:`iter_observations` with the matching working cameras.

    cameras: the calibrated cameras, one per mask folder, in the same order; each is fitted to its
    masks' size with ``align`` (:func:`fit_camera_to_image`) and resized to ``config.working_size``.
    """
    cams = list(cameras)
    if len(cams) != len(mask_dirs):
        raise ValueError(f"cameras: expected one per mask folder ({len(mask_dirs)}), got {len(cams)}")
    sizes = []
    for d in mask_dirs:
        first = mask_files(d)[0]
        m = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
        if m is None:
            raise ValueError(f"{first}: cannot read as an image")
        sizes.append((m.shape[1], m.shape[0]))
    wcams = working_cameras(cams, sizes, config.working_size, align)
    idx, obs = [], []
    for f, o in iter_observations(mask_dirs, config, frames=frames, keypoints=keypoints, mapping=mapping,
                                  videos=videos):
        idx.append(f)
        obs.append(o)
    log.info("loaded %d frames x %d cameras at %dx%d", len(obs), len(cams), *config.working_size)
    return ObservationSet(wcams, np.array(idx, dtype=np.int64), obs)
