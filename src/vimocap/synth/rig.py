"""The synthetic camera rig and the IMU world heading.

K cameras stand around the capture centre (azimuths evenly spread plus jitter), 3-6 m away,
1-2 m high, each looking at the subject's mid-trajectory at about hip-to-chest height. Each has
its own realistic intrinsics (focal length 0.8-1.0 x width, principal point a few pixels off
centre, mild barrel distortion ``k1 < 0``). A camera that would cut the subject off at some
moment is moved back along its viewing ray until the whole body stays inside the image
(up to :attr:`RigConfig.max_distance`).

The IMUs' global frame ``I`` is turned against the camera world ``W`` by a random heading about
z (``R_WI = rot_z(psi)``, ``|psi|`` in ``heading_deg``), unless ``align_world``.

Convention: OpenCV cameras (:class:`vimocap.vision.Camera`), metres, radians; ``W`` Z-up.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from vimocap._validate import as_rng, check_int
from vimocap.geometry import rot_z
from vimocap.vision.camera import Camera, intrinsic_matrix

logger = logging.getLogger(__name__)

__all__ = ["RigConfig", "Rig", "make_rig", "random_R_WI"]


def _range(v, name: str, lo: float = -math.inf) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"RigConfig.{name}: expected a (min, max) pair of numbers, got {v!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b):
        raise ValueError(f"RigConfig.{name}: expected finite min <= max (min >= {lo}), got {v!r}")
    return a, b


@dataclass(frozen=True)
class RigConfig:
    """Options of :func:`make_rig`.

    cameras: number of cameras K. width, height: image size, pixels. fps: frame rate.
    distance: range of camera distances from the capture centre (horizontal), metres.
    camera_height: range of camera heights above the ground, metres.
    target_height: height of the point the cameras look at, metres.
    focal_factor: range of ``fx / width``. distortion_k1: range of ``k1`` (barrel: negative).
    azimuth_jitter_deg: random deviation from evenly spread azimuths, degrees.
    margin: fraction of the image size kept free around the subject.
    max_distance: cameras are moved back at most to this distance, metres.
    align_world: ``R_WI = I`` (the IMU frame aligned with the world), else a random heading
    with ``|psi|`` in ``heading_deg`` (degrees).
    """

    cameras: int = 4
    width: int = 960
    height: int = 540
    fps: float = 50.0
    distance: tuple[float, float] = (3.0, 6.0)
    camera_height: tuple[float, float] = (1.0, 2.0)
    target_height: float = 0.95
    focal_factor: tuple[float, float] = (0.8, 1.0)
    distortion_k1: tuple[float, float] = (-0.12, -0.03)
    azimuth_jitter_deg: float = 15.0
    margin: float = 0.02
    max_distance: float = 10.0
    align_world: bool = False
    heading_deg: tuple[float, float] = (20.0, 60.0)

    def __post_init__(self) -> None:
        check_int(self.cameras, "RigConfig.cameras", 1, 64)
        for f in ("width", "height"):
            v = getattr(self, f)
            check_int(v, f"RigConfig.{f} (pixels)", 16, 8192)
            if v % 2:
                raise ValueError(f"RigConfig.{f}: expected an even number of pixels (H.264 4:2:0 video), got {v}")
        if not (isinstance(self.fps, (int, float)) and math.isfinite(self.fps) and 1.0 <= self.fps <= 240.0):
            raise ValueError(f"RigConfig.fps: expected a frame rate in [1, 240] Hz, got {self.fps!r}")
        _range(self.distance, "distance", 0.5)
        _range(self.camera_height, "camera_height", 0.0)
        _range(self.focal_factor, "focal_factor", 0.1)
        _range(self.distortion_k1, "distortion_k1", -0.5)
        _range(self.heading_deg, "heading_deg", 0.0)
        if not (math.isfinite(self.max_distance) and self.max_distance >= self.distance[1]):
            raise ValueError(f"RigConfig.max_distance: expected at least the largest distance {self.distance[1]} m, "
                             f"got {self.max_distance!r}")
        if not 0 <= self.margin < 0.4:
            raise ValueError(f"RigConfig.margin: expected a fraction in [0, 0.4), got {self.margin!r}")


@dataclass(frozen=True)
class Rig:
    """The cameras (in order ``cam0`` ...), the look-at target (3,) and the IMU world rotation
    ``R_WI`` (3, 3)."""

    cameras: tuple[Camera, ...]
    target_W: np.ndarray
    R_WI: np.ndarray


def random_R_WI(heading_deg: tuple[float, float] = (20.0, 60.0), rng=None) -> np.ndarray:
    """``rot_z(psi)`` with ``|psi|`` uniform in ``heading_deg`` (degrees) and a random sign."""
    gen = as_rng(rng)
    lo, hi = heading_deg
    psi = math.radians(float(gen.uniform(lo, hi))) * (1.0 if gen.random() < 0.5 else -1.0)
    return rot_z(psi)


def _fits(cam: Camera, points_W: np.ndarray, margin_px: float) -> bool:
    uv, ok = cam.project_with_mask(points_W)
    return bool(np.all(ok) and np.all(cam.in_image(uv, margin_px)))


def make_rig(config: RigConfig, points_W: np.ndarray, rng=None) -> Rig:
    """Cameras around the subject whose body points ``points_W`` (..., 3) (joint centres, head
    top, toes ... over the whole motion) must stay in view; see the module docstring.

    Draws from ``rng`` in a fixed order: azimuth phase, then per camera the azimuth jitter,
    distance, height, target jitter, focal length, principal point and distortion; then R_WI.
    """
    gen = as_rng(rng)
    pts = np.asarray(points_W, dtype=np.float64).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), config.target_height])
    K = config.cameras
    phase = float(gen.uniform(0.0, 2.0 * math.pi))
    cams = []
    for k in range(K):
        az = phase + 2.0 * math.pi * k / K + math.radians(config.azimuth_jitter_deg) * float(gen.uniform(-1, 1))
        dist = float(gen.uniform(*config.distance))
        h = float(gen.uniform(*config.camera_height))
        target = centre + np.array([gen.uniform(-0.15, 0.15), gen.uniform(-0.15, 0.15), gen.uniform(-0.1, 0.1)])
        f = config.width * float(gen.uniform(*config.focal_factor))
        fy = f * (1.0 + float(gen.uniform(-0.002, 0.002)))
        cx = 0.5 * (config.width - 1) + float(gen.uniform(-0.01, 0.01)) * config.width
        cy = 0.5 * (config.height - 1) + float(gen.uniform(-0.01, 0.01)) * config.height
        k1 = float(gen.uniform(*config.distortion_k1))
        dist_coeffs = np.array([k1, -0.3 * k1 * float(gen.uniform(0.0, 1.0)), float(gen.uniform(-5e-4, 5e-4)),
                                float(gen.uniform(-5e-4, 5e-4)), 0.0])
        Kmat = intrinsic_matrix(f, fy, cx, cy)
        direction = np.array([math.cos(az), math.sin(az)])
        margin_px = config.margin * min(config.width, config.height)
        d = dist
        while True:
            eye = np.array([centre[0] + d * direction[0], centre[1] + d * direction[1], h])
            cam = Camera.look_at(f"cam{k}", config.width, config.height, Kmat, eye, target, dist=dist_coeffs,
                                 fps=float(config.fps))
            if _fits(cam, pts, margin_px) or d >= config.max_distance:
                break
            d = min(d + 0.25, config.max_distance)
        if not _fits(cam, pts, margin_px):
            logger.warning("rig: %s at the maximum distance %.1f m still cuts the subject off at times", cam.name, d)
        elif d > dist + 1e-9:
            logger.info("rig: %s moved back from %.2f m to %.2f m to keep the subject in view", cam.name, dist, d)
        cams.append(cam)
    R_WI = np.eye(3) if config.align_world else random_R_WI(config.heading_deg, gen)
    return Rig(tuple(cams), centre, R_WI)
