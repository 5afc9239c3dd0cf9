"""2D body keypoints from detectors, and their mapping onto the body model's joints.

Readers (each returns a :class:`KeypointTrack`):

- :func:`read_mediapipe_json`: MediaPipe Pose 33 landmarks, one JSON file per camera::

      {"format": "mediapipe_pose_33", "image_size": [w, h], "fps": 60,
       "frames": [{"frame": 0, "keypoints": [[x_px, y_px, visibility], ... 33]}, ...]}

  ``keypoints`` may be ``null`` (no person in that frame).
- :func:`read_coco_json`: COCO-17 person keypoints, either COCO *results* (a list of
  ``{"image_id", "keypoints": [x, y, score] * 17 (flat, 51 numbers), "score"}``, several per
  image) or MMPose predictions (a list of ``{"frame_id", "instances": [{"keypoints": [[x, y]] * 17,
  "keypoint_scores": [17]}]}``).
- :func:`read_openpose_folder`: OpenPose BODY_25, one JSON file per frame
  (``*_000000000012_keypoints.json`` with ``people[].pose_keypoints_2d`` = [x, y, c] * 25).

Where a frame has several people, the one with the highest mean keypoint score is kept.

Pixel convention: the returned keypoints are in OpenCV pixel coordinates (centre of the
top-left pixel at ``(0, 0)``, as :meth:`vimocap.vision.camera.Camera.project`). Detectors that
give coordinates from the top-left image *corner* (MediaPipe's ``x_norm * w``) are shifted by
``-0.5`` pixel; OpenPose, COCO and MMPose already use pixel indices (``pixel_origin="center"``).
Missing keypoints have ``u = v = NaN`` and confidence 0.

:class:`KeypointMapping` says how a format's landmarks (averages of one or more landmarks, e.g.
the ears' midpoint) correspond to points of the body model (affine combinations of
``model.joint_position_names``, e.g. the head centre between ``neck`` and ``head_top``).
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

from vimocap._validate import check_choice, check_int
from vimocap.body.model import BodyModel

log = logging.getLogger(__name__)

__all__ = [
    "MEDIAPIPE_33",
    "COCO_17",
    "BODY_25",
    "FORMATS",
    "KeypointTrack",
    "KeypointMapping",
    "read_mediapipe_json",
    "read_coco_json",
    "read_openpose_folder",
    "read_keypoints",
    "keypoint_mapping",
    "keypoints_where",
    "to_working_pixels",
]

MEDIAPIPE_33 = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)
COCO_17 = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
    "right_ankle",
)
BODY_25 = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow", "left_wrist",
    "mid_hip", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle", "right_eye",
    "left_eye", "right_ear", "left_ear", "left_big_toe", "left_small_toe", "left_heel", "right_big_toe",
    "right_small_toe", "right_heel",
)
#: Landmark names per format.
FORMATS: dict[str, tuple[str, ...]] = {"mediapipe_pose_33": MEDIAPIPE_33, "coco_17": COCO_17, "body_25": BODY_25}


@dataclass(frozen=True)
class KeypointTrack:
    """Keypoints of one camera over frames.

    format: a key of :data:`FORMATS`; names: its landmark names (L,). frames: (T,) int frame
    indices. keypoints: (T, L, 3) float64 (u, v, confidence), OpenCV pixels of the source image,
    u = v = NaN and confidence 0 where missing. image_size: (width, height) of the source image
    where the file gives it, else None. fps: frame rate where given. source: the file or folder.
    """

    format: str
    names: tuple[str, ...]
    frames: np.ndarray
    keypoints: np.ndarray
    image_size: tuple[int, int] | None = None
    fps: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        check_choice(self.format, "format", sorted(FORMATS))
        k = np.asarray(self.keypoints, dtype=np.float64)
        f = np.asarray(self.frames, dtype=np.int64)
        if k.ndim != 3 or k.shape[1:] != (len(self.names), 3) or f.shape != (k.shape[0],):
            raise ValueError(f"keypoints: expected (T, {len(self.names)}, 3) with frames (T,), got {k.shape} and "
                             f"frames {f.shape}")
        object.__setattr__(self, "keypoints", k)
        object.__setattr__(self, "frames", f)

    def __len__(self) -> int:
        return int(self.frames.size)

    def at(self, frame: int) -> np.ndarray:
        """(L, 3) keypoints of frame index ``frame`` (all missing if the file has no such frame)."""
        i = np.flatnonzero(self.frames == frame)
        if i.size == 0:
            out = np.full((len(self.names), 3), np.nan)
            out[:, 2] = 0.0
            return out
        return self.keypoints[int(i[0])].copy()


# ---------------------------------------------------------------------------------------------- readers
def _load_json(path: Path):
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None


def _points(value, n: int, dims: int, where: str) -> np.ndarray:
    """A list of n points of `dims` numbers (nested or flat) -> (n, dims) float; ValueError naming `where`."""
    if not isinstance(value, list):
        raise ValueError(f"{where}: expected a list of {n} x {dims} numbers, got {type(value).__name__}")
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected numbers only (nested lists of {dims}), got a ragged or non-numeric "
                         f"list") from None
    if a.ndim == 1 and a.size == n * dims:
        a = a.reshape(n, dims)
    if a.shape != (n, dims):
        raise ValueError(f"{where}: expected {n} points of {dims} numbers ({n * dims} values), got shape {a.shape}")
    return a


def _finish(a: np.ndarray, conf: np.ndarray | None, origin_shift: float) -> np.ndarray:
    """(L, 2|3) -> (L, 3) (u, v, conf) with missing points NaN/0; shift pixels by origin_shift."""
    out = np.empty((a.shape[0], 3))
    out[:, :2] = a[:, :2] + origin_shift
    out[:, 2] = a[:, 2] if conf is None else conf
    bad = ~np.all(np.isfinite(out), axis=1) | (out[:, 2] <= 0)
    out[bad, :2] = np.nan
    out[bad, 2] = 0.0
    return out


def _origin_shift(pixel_origin: str) -> float:
    if pixel_origin == "corner":
        return -0.5
    if pixel_origin == "center":
        return 0.0
    raise ValueError(f"pixel_origin: expected 'corner' or 'center', got {pixel_origin!r}")


def _image_size(value, where: str) -> tuple[int, int] | None:
    if value is None:
        return None
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in value)):
        raise ValueError(f"{where}: expected [width, height] in pixels, got {value!r}")
    return int(value[0]), int(value[1])


def read_mediapipe_json(path, *, pixel_origin: str = "corner") -> KeypointTrack:
    """MediaPipe Pose 33-landmark JSON (the module docstring's format) -> :class:`KeypointTrack`.

    ``pixel_origin="corner"``: the file's pixels are ``x_norm * w`` (MediaPipe, origin at the image
    corner) and are shifted by -0.5 to OpenCV pixel centres; ``"center"`` keeps them.
    """
    path = Path(path)
    shift = _origin_shift(pixel_origin)
    doc = _load_json(path)
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object with 'format' and 'frames', got {type(doc).__name__}")
    fmt = doc.get("format")
    if fmt != "mediapipe_pose_33":
        raise ValueError(f"{path}: field 'format': expected 'mediapipe_pose_33', got {fmt!r}")
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise ValueError(f"{path}: field 'frames': expected a list, got {type(frames).__name__}")
    size = _image_size(doc.get("image_size"), f"{path}: field 'image_size'")
    fps = doc.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0):
        raise ValueError(f"{path}: field 'fps': expected a positive number, got {fps!r}")
    idx, kps = [], []
    for i, fr in enumerate(frames):
        if not isinstance(fr, dict) or "frame" not in fr or "keypoints" not in fr:
            raise ValueError(f"{path}: field 'frames[{i}]': expected an object with 'frame' and 'keypoints', got "
                             f"{str(fr)[:80]}")
        f = fr["frame"]
        check_int(f, f"{path}: field 'frames[{i}].frame'", 0)
        if fr["keypoints"] is None:
            k = np.full((33, 3), np.nan)
            k[:, 2] = 0.0
        else:
            k = _finish(_points(fr["keypoints"], 33, 3, f"{path}: field 'frames[{i}].keypoints'"), None, shift)
        idx.append(f)
        kps.append(k)
    _check_increasing(idx, path)
    return KeypointTrack("mediapipe_pose_33", MEDIAPIPE_33, np.array(idx, dtype=np.int64),
                         np.array(kps).reshape(-1, 33, 3), size, None if fps is None else float(fps), str(path))


def _check_increasing(idx: list[int], path) -> None:
    if any(b <= a for a, b in pairwise(idx)):
        raise ValueError(f"{path}: field 'frame': expected strictly increasing frame indices, got {idx[:10]}...")


def _best_person(candidates: list[np.ndarray]) -> np.ndarray:
    """The (L, 3) candidate with the highest mean confidence."""
    scores = [float(np.mean(c[:, 2])) for c in candidates]
    return candidates[int(np.argmax(scores))]


def read_coco_json(path, *, pixel_origin: str = "center") -> KeypointTrack:
    """COCO-17 keypoints: COCO results or MMPose predictions (see the module docstring).

    Frames are the ``image_id`` (COCO) or ``frame_id`` (MMPose; the list position where absent),
    which must be integers; per frame the person with the highest mean score is kept.
    """
    path = Path(path)
    shift = _origin_shift(pixel_origin)
    doc = _load_json(path)
    if isinstance(doc, dict) and isinstance(doc.get("annotations"), list):
        doc = doc["annotations"]  # a COCO ground-truth-style file
    if not isinstance(doc, list):
        raise ValueError(f"{path}: expected a JSON list of detections (COCO results) or frames (MMPose), got "
                         f"{type(doc).__name__}")
    per_frame: dict[int, list[np.ndarray]] = {}
    for i, item in enumerate(doc):
        def where(field: str, i: int = i) -> str:
            return f"{path}: field '[{i}]{field}'"

        if not isinstance(item, dict):
            raise ValueError(f"{where('')}: expected an object, got {type(item).__name__}")
        if "instances" in item:  # MMPose
            f = item.get("frame_id", i)
            check_int(f, where(".frame_id"))
            inst = item["instances"]
            if not isinstance(inst, list):
                raise ValueError(f"{where('.instances')}: expected a list, got {type(inst).__name__}")
            people = per_frame.setdefault(f, [])
            for j, person in enumerate(inst):
                if not isinstance(person, dict) or "keypoints" not in person:
                    raise ValueError(f"{where(f'.instances[{j}]')}: expected an object with 'keypoints'")
                xy = _points(person["keypoints"], 17, 2, where(f".instances[{j}].keypoints"))
                sc = person.get("keypoint_scores", [1.0] * 17)
                s = _points([[v] for v in sc] if isinstance(sc, list) else sc, 17, 1,
                            where(f".instances[{j}].keypoint_scores"))
                people.append(_finish(xy, s[:, 0], shift))
        elif "keypoints" in item:  # COCO results
            f = item.get("image_id")
            check_int(f, f"{where('.image_id')} (a frame index)")
            k = _points(item["keypoints"], 17, 3, where(".keypoints"))
            per_frame.setdefault(f, []).append(_finish(k, None, shift))
        else:
            raise ValueError(f"{where('')}: expected 'keypoints' (COCO results) or 'instances' (MMPose), got keys "
                             f"{sorted(item)}")
    frames = sorted(per_frame)
    kps = []
    for f in frames:
        if per_frame[f]:
            kps.append(_best_person(per_frame[f]))
        else:
            k = np.full((17, 3), np.nan)
            k[:, 2] = 0.0
            kps.append(k)
    return KeypointTrack("coco_17", COCO_17, np.array(frames, dtype=np.int64), np.array(kps).reshape(-1, 17, 3),
                         source=str(path))


_OPENPOSE_NUMBER = re.compile(r"(\d+)(?=\D*$)")


def read_openpose_folder(folder, *, pattern: str = "*_keypoints.json", pixel_origin: str = "center") -> KeypointTrack:
    """OpenPose BODY_25 per-frame JSON files in ``folder`` -> :class:`KeypointTrack`.

    The frame index is the last number in each file name (``video_000000000012_keypoints.json`` -> 12).
    Confidence 0 marks a missing joint (OpenPose writes 0, 0, 0); of several people the one with
    the highest mean confidence is kept; a file with no people gives a frame with all missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: expected a folder of OpenPose JSON files, not found")
    files = sorted(folder.glob(pattern))
    if not files:
        raise ValueError(f"{folder}: no files matching {pattern!r}")
    entries = []
    for path in files:
        m = _OPENPOSE_NUMBER.search(path.name.replace("_keypoints.json", ""))
        if m is None:
            raise ValueError(f"{path}: expected a frame number in the file name")
        doc = _load_json(path)
        if not isinstance(doc, dict) or not isinstance(doc.get("people"), list):
            raise ValueError(f"{path}: field 'people': expected a list")
        people = []
        for j, person in enumerate(doc["people"]):
            if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
                raise ValueError(f"{path}: field 'people[{j}].pose_keypoints_2d': missing")
            k = _points(person["pose_keypoints_2d"], 25, 3, f"{path}: field 'people[{j}].pose_keypoints_2d'")
            people.append(_finish(k, None, _origin_shift(pixel_origin)))
        if people:
            k = _best_person(people)
        else:
            k = np.full((25, 3), np.nan)
            k[:, 2] = 0.0
        entries.append((int(m.group(1)), k))
    entries.sort(key=lambda e: e[0])
    idx = [e[0] for e in entries]
    if len(set(idx)) != len(idx):
        raise ValueError(f"{folder}: field 'frame number': two files share a frame number")
    return KeypointTrack("body_25", BODY_25, np.array(idx, dtype=np.int64), np.array([e[1] for e in entries]),
                         source=str(folder))


def read_keypoints(path, format: str | None = None) -> KeypointTrack:
    """Read keypoints of one camera, guessing the format when not given: a folder is OpenPose; a
    JSON object with ``"format": "mediapipe_pose_33"`` is MediaPipe; a JSON list is COCO-17/MMPose."""
    path = Path(path)
    if format is None:
        if path.is_dir():
            format = "body_25"
        else:
            doc = _load_json(path)
            format = "mediapipe_pose_33" if isinstance(doc, dict) and "frames" in doc else "coco_17"
    if format == "mediapipe_pose_33":
        return read_mediapipe_json(path)
    if format == "coco_17":
        return read_coco_json(path)
    if format == "body_25":
        return read_openpose_folder(path)
    raise ValueError(f"format: expected one of {sorted(FORMATS)}, got {format!r}")


# ---------------------------------------------------------------------------------------------- mapping
@dataclass(frozen=True)
class KeypointMapping:
    """Correspondence of ``J`` detector keypoints and points of the body model.

    names: (J,) names of the matched points. landmark_weights: (J, L) each row averages landmarks
    of the format (rows sum to 1). model_names: the model's ``joint_position_names`` (P,).
    model_weights: (J, P) each row an affine combination (sum 1) of the model's joint positions.
    format: the keypoint format.
    """

    format: str
    names: tuple[str, ...]
    landmark_weights: np.ndarray
    model_names: tuple[str, ...]
    model_weights: np.ndarray

    def __post_init__(self) -> None:
        A = np.asarray(self.landmark_weights, dtype=np.float64)
        B = np.asarray(self.model_weights, dtype=np.float64)
        J = len(self.names)
        if A.shape != (J, len(FORMATS[self.format])) or B.shape != (J, len(self.model_names)):
            raise ValueError(f"KeypointMapping: expected landmark_weights ({J}, {len(FORMATS[self.format])}) and "
                             f"model_weights ({J}, {len(self.model_names)}), got {A.shape} and {B.shape}")
        if not (np.allclose(A.sum(axis=1), 1) and np.allclose(B.sum(axis=1), 1)):
            raise ValueError("KeypointMapping: expected every row of landmark_weights and model_weights to sum to 1")
        object.__setattr__(self, "landmark_weights", A)
        object.__setattr__(self, "model_weights", B)

    def __len__(self) -> int:
        return len(self.names)

    def apply(self, keypoints) -> np.ndarray:
        """Detector keypoints (..., L, 3) -> matched keypoints (..., J, 3): the weighted mean of the
        landmarks' pixels, confidence the minimum of theirs (0 and NaN pixels if any is missing)."""
        k = np.asarray(keypoints, dtype=np.float64)
        if k.shape[-2:] != (self.landmark_weights.shape[1], 3):
            raise ValueError(f"keypoints: expected (..., {self.landmark_weights.shape[1]}, 3) for {self.format}, "
                             f"got {k.shape}")
        A = self.landmark_weights
        used = A > 0
        uv = np.einsum("jl,...lc->...jc", A, np.where(np.isfinite(k[..., :2]), k[..., :2], 0.0))
        conf = np.where(np.isfinite(k[..., 2]), k[..., 2], 0.0)
        c = np.min(np.where(used, conf[..., None, :], np.inf), axis=-1)
        c = np.where(np.isfinite(c), c, 0.0)
        uv = np.where((c > 0)[..., None], uv, np.nan)
        return np.concatenate([uv, c[..., None]], axis=-1)

    def model_points(self, joint_positions) -> np.ndarray:
        """Model joint positions (..., P, 3) (``joint_positions(model, poses)``) -> matched points (..., J, 3)."""
        p = np.asarray(joint_positions, dtype=np.float64)
        if p.shape[-2] != self.model_weights.shape[1]:
            raise ValueError(f"joint_positions: expected (..., {self.model_weights.shape[1]}, 3) in the order of "
                             f"model.joint_position_names, got {p.shape}")
        return np.einsum("jp,...pc->...jc", self.model_weights, p)


def keypoints_where(model: BodyModel, mapping: KeypointMapping, *, fixed_in: int | None = None,
                    moved_by=None) -> tuple[int, ...]:
    """The keypoints of ``mapping`` whose model points are all fixed in segment ``fixed_in`` (its
    own joint centre, its children's, its sites), or all moved by the segments flagged in
    ``moved_by`` (S,) bool (a limb: the joint centres below its root, the sites on it). A joint
    centre is fixed in its own segment and its parent's, a site in its segment; give one of the two."""
    if (fixed_in is None) == (moved_by is None):
        raise ValueError("keypoints_where: give fixed_in (a segment index) or moved_by (segment flags), one of them")
    segs = [{p, j.parent_segment} - {-1} for p, j in enumerate(model.joints)]
    segs += [{model.segment_index(st.segment)} for st in model.sites]
    if fixed_in is not None:
        ok = [fixed_in in s for s in segs]
    else:
        flags = np.asarray(moved_by, dtype=bool)
        ok = [bool(flags[list(s)].all()) for s in segs]
    out = []
    for k in range(len(mapping)):
        pts = np.flatnonzero(np.abs(mapping.model_weights[k]) > 1e-12)
        if pts.size and all(ok[p] for p in pts):
            out.append(k)
    return tuple(out)


def _head_centre_weight(model: BodyModel) -> float:
    """t such that neck + t (head_top - neck) is the point of that line nearest the head capsule's centre."""
    k = model.segment_index("head")
    seg = model.segments[k]
    centre = model.zero_centres[k] + model.rest_R_WB[k] @ (0.5 * (seg.capsules[0].p0 + seg.capsules[0].p1))
    names = model.joint_position_names
    from vimocap.body.fk import joint_positions

    P = joint_positions(model, model.zero_pose())
    a, b = P[names.index("neck")], P[names.index("head_top")]
    t = float(np.dot(centre - a, b - a) / np.dot(b - a, b - a))
    return min(max(t, 0.0), 1.0)


# target -> (landmarks averaged, per format). "head" is the ears' midpoint (~ the head centre).
_LANDMARKS: dict[str, dict[str, tuple[str, ...]]] = {
    "mediapipe_pose_33": {"head": ("left_ear", "right_ear"), "r_heel": ("right_heel",), "l_heel": ("left_heel",),
                          "r_toe": ("right_foot_index",), "l_toe": ("left_foot_index",)},
    "coco_17": {"head": ("left_ear", "right_ear")},
    "body_25": {"head": ("left_ear", "right_ear"), "r_heel": ("right_heel",), "l_heel": ("left_heel",),
                "r_toe": ("right_big_toe",), "l_toe": ("left_big_toe",)},
}
_LIMBS = {
    "r_hip": "right_hip", "l_hip": "left_hip", "r_knee": "right_knee", "l_knee": "left_knee",
    "r_ankle": "right_ankle", "l_ankle": "left_ankle", "r_shoulder": "right_shoulder", "l_shoulder": "left_shoulder",
    "r_elbow": "right_elbow", "l_elbow": "left_elbow", "r_hand": "right_wrist", "l_hand": "left_wrist",
}
#: Targets in order. r_hand / l_hand are the model's wrist sites.
_TARGETS = ("r_hip", "l_hip", "r_knee", "l_knee", "r_ankle", "l_ankle", "r_shoulder", "l_shoulder", "r_elbow",
            "l_elbow", "r_hand", "l_hand", "head", "r_heel", "l_heel", "r_toe", "l_toe")


def keypoint_mapping(format: str, model: BodyModel, *, include: Sequence[str] | None = None,
                     feet: bool = True) -> KeypointMapping:
    """The mapping of ``format``'s landmarks onto ``model`` (the default humanoid's joint names).

    Matched points: hips, knees, ankles, shoulders, elbows, wrists (-> the model's ``r_hand``/
    ``l_hand`` wrist sites), the head (ears' midpoint -> the point between ``neck`` and
    ``head_top`` nearest the head sphere's centre) and, where the format has them and ``feet``,
    heels and toes (-> ``*_heel``, ``*_toe`` sole sites). ``include`` restricts to those names.
    """
    check_choice(format, "format", sorted(FORMATS))
    lm = FORMATS[format]
    model_names = tuple(model.joint_position_names)
    table: dict[str, tuple[str, ...]] = {k: (v,) for k, v in _LIMBS.items()}
    table.update(_LANDMARKS[format])
    targets = [t for t in _TARGETS if t in table and (feet or not t.endswith(("heel", "toe")))]
    if include is not None:
        unknown = sorted(set(include) - set(targets))
        if unknown:
            raise ValueError(f"include: {unknown} not available for {format}; expected some of {targets}")
        targets = [t for t in targets if t in include]
    A = np.zeros((len(targets), len(lm)))
    B = np.zeros((len(targets), len(model_names)))
    for j, t in enumerate(targets):
        for name in table[t]:
            A[j, lm.index(name)] += 1.0 / len(table[t])
        if t == "head":
            for req in ("neck", "head_top"):
                if req not in model_names:
                    raise ValueError(f"model {model.name!r}: joint position {req!r} needed for the head is missing")
            w = _head_centre_weight(model)
            B[j, model_names.index("neck")] = 1.0 - w
            B[j, model_names.index("head_top")] = w
        else:
            if t not in model_names:
                raise ValueError(f"model {model.name!r}: no joint position {t!r} (has {list(model_names)})")
            B[j, model_names.index(t)] = 1.0
    return KeypointMapping(format, tuple(targets), A, model_names, B)


def to_working_pixels(keypoints, image_size: tuple[int, int], working_size: tuple[int, int]) -> np.ndarray:
    """Keypoints (..., 2|3) in pixels of an image of ``image_size`` (w, h) -> pixels of that image
    resized to ``working_size`` (w, h), with OpenCV's pixel-centre convention
    ``u' = (u + 0.5) * w' / w - 0.5`` (as :meth:`Camera.resized`); a confidence column passes through."""
    a = np.array(keypoints, dtype=np.float64, copy=True)
    if a.ndim < 1 or a.shape[-1] not in (2, 3):
        raise ValueError(f"keypoints: expected (..., 2) or (..., 3), got {a.shape}")
    for name, sz in (("image_size", image_size), ("working_size", working_size)):
        if len(sz) != 2 or not all(math.isfinite(v) and v > 0 for v in sz):
            raise ValueError(f"{name}: expected (width, height) > 0, got {sz!r}")
    sx = working_size[0] / image_size[0]
    sy = working_size[1] / image_size[1]
    a[..., 0] = (a[..., 0] + 0.5) * sx - 0.5
    a[..., 1] = (a[..., 1] + 0.5) * sy - 0.5
    return a
