"""What a user calibrates a synthetic rig from, for the benchmark's calibrated variant (issue #20).

A user calibrates a rig's intrinsics by filming a hand-held board in front of each camera, and its
extrinsics from marks of measured position clicked in each camera's view (Pose2Sim's "scene"
method; a floor board is too small to find in 640-pixel views from a few metres).
:func:`render_board` images a board through a :class:`~vimocap.vision.camera.Camera` with its lens
distortion, ray by ray (each pixel's ray from the camera's undistortion, 2 x 2 samples per pixel),
with optical blur and sensor noise; :func:`hand_held_poses` draws the hand-held board's poses;
:func:`write_calibration_views` writes them as PNG files in the layout ``vimocap calibrate
cameras`` reads; :func:`scene_point_survey` gives the marks' measured coordinates and clicked
pixels, each with its stated error.

Convention: the board frame ``B`` has its origin at the first inner corner, x along a row of
inner corners, y along a column, z = x cross y (into the board's back face). The square diagonally
outside the first corner (board coordinates ``(-s/2, -s/2)``) is black, the convention
:func:`vimocap.calibration.cameras.canonical_corner_order` resolves the detector's order with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vimocap._files import write_atomic_bytes
from vimocap._validate import check_number
from vimocap.calibration.cameras import Checkerboard
from vimocap.calibration.survey import Survey
from vimocap.geometry import rot_x, rot_y, rot_z
from vimocap.vision.camera import Camera

__all__ = ["BoardViewsConfig", "pixel_rays", "render_board", "hand_held_poses", "rig_centre", "scene_point_survey",
           "write_calibration_views"]


@dataclass(frozen=True)
class BoardViewsConfig:
    """hand_board: the hand-held board (inner corners, square side m). views: hand-held views per
    camera. distance: range of the hand-held board's distance from the camera, m. tilt_deg: its
    largest tilt out of the image plane, degrees. noise: RMS grey
    level noise (0-255). blur_px: Gaussian blur sigma of the optics, pixels."""

    hand_board: Checkerboard = field(default_factory=lambda: Checkerboard(7, 10, 0.05))
    views: int = 12
    distance: tuple[float, float] = (1.0, 2.0)
    tilt_deg: float = 35.0
    noise: float = 2.0
    blur_px: float = 0.6

    def __post_init__(self) -> None:
        if int(self.views) < 3:
            raise ValueError(f"views: expected at least 3 hand-held views per camera, got {self.views!r}")
        lo, hi = self.distance
        check_number(lo, "distance[0]", 0.1)
        check_number(hi, "distance[1]", lo)
        check_number(self.tilt_deg, "tilt_deg", 0.0, 80.0)
        check_number(self.noise, "noise", 0.0)
        check_number(self.blur_px, "blur_px", 0.0)


def pixel_rays(camera: Camera) -> np.ndarray:
    """(4, height, width, 3) unit rays in ``C`` of 2 x 2 samples in every pixel of ``camera`` (at
    offsets of a quarter pixel; distortion undone): what :func:`render_board` intersects."""
    w, h = camera.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return np.stack([camera.rays_C(np.stack([u + du, v + dv], axis=-1)) for du in (-0.25, 0.25) for dv in (-0.25, 0.25)])


def render_board(camera: Camera, board: Checkerboard, R_CB, t_CB, *, rng: np.random.Generator | None = None,
                 noise: float = 0.0, blur_px: float = 0.0, background: float = 128.0, margin: float = 0.5,
                 rays: np.ndarray | None = None) -> np.ndarray:
    """(height, width) uint8 grey image of ``board`` at pose ``(R_CB, t_CB)`` (board -> camera,
    metres) through ``camera`` (its intrinsics and distortion; its pose is not used).

    The board is printed with a white border of ``margin`` squares beyond its outer squares and
    seen against a uniform ``background`` grey; each pixel averages 2 x 2 rays (``rays``: the
    camera's :func:`pixel_rays`, computed here where not given). ``noise`` (RMS grey levels)
    needs ``rng``."""
    if noise > 0 and rng is None:
        raise ValueError("noise: needs rng")
    R_CB = np.asarray(R_CB, float)
    t_CB = np.asarray(t_CB, float)
    w, h = camera.size
    rays = pixel_rays(camera) if rays is None else rays
    if rays.shape != (4, h, w, 3):
        raise ValueError(f"rays: expected (4, {h}, {w}, 3) rays of camera {camera.name!r}, got {rays.shape}")
    n = R_CB[:, 2]
    img: np.ndarray = np.zeros((h, w))
    for d in rays:
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (t_CB @ n) / (d @ n)
            P = lam[..., None] * d - t_CB
        xy = P @ R_CB[:, :2] / board.square  # board coordinates in squares, corner 0 at (0, 0)
        hit = np.isfinite(lam) & (lam > 0)
        # squares: index i = floor(x) + 1 in 0..columns along x, j likewise; square (0, 0) is black
        i = np.floor(np.where(hit, xy[..., 0], -1e9)) + 1
        j = np.floor(np.where(hit, xy[..., 1], -1e9)) + 1
        inside = hit & (i >= 0) & (i <= board.columns) & (j >= 0) & (j <= board.rows)
        x, y = xy[..., 0], xy[..., 1]
        border = hit & ~inside & (x >= -1 - margin) & (x < board.columns + margin) & (y >= -1 - margin) & (y < board.rows + margin)
        val = np.full((h, w), float(background))
        val[border | inside] = 255.0
        val[inside & ((i + j) % 2 == 0)] = 0.0
        img += val
    img /= len(rays)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise > 0:
        assert rng is not None
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _board_centre(board: Checkerboard) -> np.ndarray:
    return np.array([(board.columns - 1) / 2, (board.rows - 1) / 2, 0.0]) * board.square


def hand_held_poses(camera: Camera, board: Checkerboard, n: int, *, rng: np.random.Generator,
                    distance: tuple[float, float] = (1.0, 2.0), tilt_deg: float = 35.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` poses ``(R_CB, t_CB)`` of a hand-held board in front of ``camera``: its centre at a
    distance drawn in ``distance`` (m) along a ray through the image's central 60 %, its printed
    front (+z) towards the camera, tilted by up to ``tilt_deg`` about the camera's x and y axes and
    turned about its normal; the whole board in
    view (redrawn otherwise, up to 200 tries per pose)."""
    w, h = camera.size
    corners_B = board.object_points()
    out = []
    for _ in range(int(n)):
        for _try in range(200):
            uv = np.array([w * rng.uniform(0.2, 0.8), h * rng.uniform(0.2, 0.8)])
            centre_C = camera.rays_C(uv) * rng.uniform(*distance)
            t = math.radians(tilt_deg)
            # the printed front (board +z) faces the camera, then tilted and turned
            R = rot_x(rng.uniform(-t, t)) @ rot_y(rng.uniform(-t, t)) @ rot_x(math.pi) @ rot_z(rng.uniform(-0.5, 0.5))
            t_CB = centre_C - R @ _board_centre(board)
            X_C = corners_B @ R.T + t_CB
            uv_c = camera.with_pose(np.eye(3), np.zeros(3)).project(X_C)
            if np.all(np.isfinite(uv_c)) and np.all((uv_c > 8) & (uv_c < np.array([w, h]) - 8)):
                out.append((R, t_CB))
                break
        else:
            raise ValueError(f"camera {camera.name!r}: no hand-held board pose keeps the board in view "
                             f"(distance {distance} m may be too close for a {w}x{h} image)")
    return out


def rig_centre(cameras: Sequence[Camera]) -> np.ndarray:
    """(3,) the point nearest every camera's optical axis in the least-squares sense, in ``W``
    (metres): the middle of the capture space, where the survey's marks go."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c in cameras:
        d = c.optical_axis_W
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c.center_W
    return np.linalg.solve(A, b)


def scene_point_survey(cameras: Sequence[Camera], *, rng: np.random.Generator, click_px: float = 1.0,
                       measure_m: float = 0.005, half_size: float = 1.0, box_height: float = 0.9) -> Survey:
    """A user's survey for the extrinsics (Pose2Sim's "scene" method): marks of measured position
    around the capture space's middle (:func:`rig_centre`) -- the corners and edge midpoints of a
    ``2 half_size`` square taped on the floor and the four top corners of a ``box_height`` box at
    its centre, 12 points, not coplanar -- and their pixels as clicked in each camera.

    Returns the :class:`~vimocap.calibration.survey.Survey` (``vimocap calibrate cameras --survey``
    reads it from its file): ``points_W`` (12, 3) the *measured* coordinates (the true ones plus
    ``measure_m`` RMS tape-measure error per axis, metres) and per camera (12, 2) the *clicked*
    pixels (the true projections plus ``click_px`` RMS per axis; NaN where a mark is out of view)."""
    c = rig_centre(cameras)
    s = float(half_size)
    floor = [[x, y, 0.0] for x, y in ((-s, -s), (0, -s), (s, -s), (s, 0), (s, s), (0, s), (-s, s), (-s, 0))]
    box = [[x, y, box_height] for x, y in ((-0.25, -0.2), (0.25, -0.2), (0.25, 0.2), (-0.25, 0.2))]
    names = tuple(f"floor_{k}" for k in range(len(floor))) + tuple(f"box_{k}" for k in range(len(box)))
    true_W = np.array(floor + box) + [c[0], c[1], 0.0]
    measured = true_W + rng.normal(0.0, measure_m, true_W.shape)
    clicks = {}
    for cam in cameras:
        uv = cam.project(true_W) + rng.normal(0.0, click_px, (len(true_W), 2))
        seen = np.asarray(np.isfinite(uv).all(axis=1) & (uv >= 0).all(axis=1) & (uv < np.array(cam.size)).all(axis=1))
        clicks[cam.name] = np.where(seen[:, None], uv, np.nan)
    return Survey(names, measured, clicks)


def write_calibration_views(cameras: Sequence[Camera], folder, config: BoardViewsConfig = BoardViewsConfig(), *,
                            rng: np.random.Generator) -> dict[str, list[Path]]:
    """For each camera of a rig, ``config.views`` views of the hand-held board
    (``<folder>/<camera>/hand_NN.png``, what ``vimocap calibrate cameras --images <folder>/<camera>``
    reads). Returns per camera the paths written; every file is written atomically."""
    folder = Path(folder)
    out: dict[str, list[Path]] = {}
    for cam in cameras:
        d = folder / cam.name
        d.mkdir(parents=True, exist_ok=True)
        hand = []
        rays = pixel_rays(cam)
        for k, (R, t) in enumerate(hand_held_poses(cam, config.hand_board, config.views, rng=rng,
                                                   distance=config.distance, tilt_deg=config.tilt_deg)):
            img = render_board(cam, config.hand_board, R, t, rng=rng, noise=config.noise, blur_px=config.blur_px,
                               rays=rays)
            p = d / f"hand_{k:02d}.png"
            write_atomic_bytes(p, cv2.imencode(".png", img)[1].tobytes())
            hand.append(p)
        out[cam.name] = hand
    return out
