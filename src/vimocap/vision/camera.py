"""The OpenCV pinhole camera with lens distortion, batched over points.

A :class:`Camera` holds the intrinsics ``K`` (3, 3) and distortion ``dist``, the image size and the
world-to-camera pose:

    x_C = R_CW @ x_W + t_CW          (metres; C is OpenCV: x right, y down, z forward)

so the camera centre in the world is ``center_W = -R_CW.T @ t_CW`` and ``t_CW`` is the world origin
seen from the camera (not the camera position). This is exactly OpenCV's ``rvec``/``tvec``
(``R_CW = cv2.Rodrigues(rvec)[0]``, ``t_CW = tvec``).

Projection is OpenCV's model (as ``cv2.projectPoints``), with ``x' = x_C / z_C``, ``y' = y_C / z_C``,
``r^2 = x'^2 + y'^2``::

    radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
    x'' = x' radial + 2 p1 x' y' + p2 (r^2 + 2 x'^2)
    y'' = y' radial + p1 (r^2 + 2 y'^2) + 2 p2 x' y'
    u = fx x'' + cx,   v = fy y'' + cy

Convention: pixel coordinates are OpenCV's: the centre of the top-left pixel is ``(0, 0)``, ``u``
grows to the right and ``v`` downwards; pixel ``(i, j)`` covers ``[i - 0.5, i + 0.5]``, so the image
spans ``-0.5 <= u <= width - 0.5``. Distortion coefficients are ``(k1, k2, p1, p2, k3[, k4, k5, k6])``
in normalised image coordinates; the thin-prism and tilted models are not supported. ``K`` has no
skew (``cv2.projectPoints`` ignores ``K[0, 1]``, so a non-zero skew is rejected rather than silently
dropped).

Validity: a point is projected only when it lies in front of the camera (``z_C > MIN_DEPTH``) and
inside the radius where the radial distortion is still monotonic. Beyond that radius the OpenCV
polynomial folds back, and points far outside the field of view would land *inside* the image;
:meth:`Camera.project` gives NaN for them and :meth:`Camera.project_with_mask` says which they are.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit

from vimocap._validate import as_float_array, check_finite, check_matrices, check_positive, check_vectors
from vimocap._validate import readonly as _readonly
from vimocap.geometry import is_rotation_matrix, make_transform, project_to_so3

__all__ = [
    "Camera",
    "MIN_DEPTH",
    "calibration_warnings",
    "intrinsic_matrix",
    "project_points_reference",
    "project_to_cameras",
    "triangulate",
]

log = logging.getLogger(__name__)

#: Points with ``z_C <= MIN_DEPTH`` (metres) are "behind" the camera and are not projected.
MIN_DEPTH = 1e-6
#: Batches at least this large use the numba kernel; smaller ones the NumPy reference (no call overhead).
_NUMBA_MIN_POINTS = 2048
#: Tolerance on R_CW being a rotation; within it the matrix is re-orthonormalised (file round-off).
_ROTATION_TOL = 1e-6
#: Distortion-domain search: normalised radii up to this (about 87 deg off axis) are examined.
_R_SEARCH_MAX = 20.0
# cv2.undistortPoints runs a fixed 5 iterations by default (inaccurate towards the corners with strong
# distortion); iterate to convergence instead.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def intrinsic_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def _check_K(K) -> np.ndarray:
    K = check_matrices(K, "K")
    if K.shape != (3, 3):
        raise ValueError(f"K: expected shape (3, 3), got {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K: expected positive focal lengths fx = K[0,0], fy = K[1,1], got {K[0, 0]!r}, {K[1, 1]!r}")
    if K[0, 1] != 0.0:
        raise ValueError(f"K: expected zero skew K[0,1] (OpenCV's model has none), got {K[0, 1]!r}")
    if K[1, 0] != 0.0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"K: expected K[1,0] = 0 and last row (0, 0, 1), got K[1,0] = {K[1, 0]!r}, last row {K[2].tolist()}")
    return K


def _check_dist(dist) -> np.ndarray:
    if dist is None:
        return np.zeros(5)
    d = as_float_array(dist, "dist").reshape(-1)
    check_finite(d, "dist")
    if d.size == 0:
        return np.zeros(5)
    if d.size == 4:
        return np.concatenate([d, [0.0]])
    if d.size not in (5, 8):
        raise ValueError(f"dist: expected 4, 5 or 8 coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]), got {d.size}")
    return d.copy()


def _dist8(dist: np.ndarray) -> np.ndarray:
    out = np.zeros(8)
    out[: dist.size] = dist
    return out


def _radial_r2_limit(d8: np.ndarray) -> float:
    """Largest ``r^2`` up to which ``r -> r * radial(r^2)`` is increasing (inf if it is everywhere searched).

    Found on a fine geometric grid; the limit is set just before the first non-increasing step,
    or before the denominator ``1 + k4 r^2 + k5 r^4 + k6 r^6`` reaches zero.
    """
    k1, k2, _, _, k3, k4, k5, k6 = d8
    if not np.any(d8[[0, 1, 4, 5, 6, 7]]):
        return math.inf
    r = np.concatenate([[0.0], np.geomspace(1e-4, _R_SEARCH_MAX, 20000)])
    r2 = r * r
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rd = r * num / np.where(den > 0, den, np.nan)
    bad = ~(den > 0)
    bad[1:] |= ~(np.diff(rd) > 0)
    if not bad.any():
        return math.inf
    first = int(np.argmax(bad))
    return float(r2[max(first - 1, 0)])


def _distort_numpy(x: np.ndarray, y: np.ndarray, d8: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k1, k2, p1, p2, k3, k4, k5, k6 = d8
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xy = x * y
    xd = x * radial + 2 * p1 * xy + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * xy
    return xd, yd


def project_points_reference(points_C, K, dist, r2_max: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """NumPy reference projection of camera-frame points.

    points_C: (..., 3) metres in C; K (3, 3); dist 4/5/8 coefficients; ``r2_max`` the squared
    normalised radius beyond which the distortion is not trusted.
    Returns ``(uv (..., 2) pixels, valid (...) bool)``; ``uv`` is NaN where not valid.
    """
    P = check_vectors(points_C, "points_C", finite=False)
    K = _check_K(K)
    d8 = _dist8(_check_dist(dist))
    with np.errstate(invalid="ignore", over="ignore"):
        z = P[..., 2]
        valid = z > MIN_DEPTH
        zs = np.where(valid, z, 1.0)
        x = P[..., 0] / zs
        y = P[..., 1] / zs
        valid &= np.isfinite(x) & np.isfinite(y) & ((x * x + y * y) <= r2_max)
        xd, yd = _distort_numpy(x, y, d8)
        uv = np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)
    uv[~valid] = np.nan
    return uv, valid


@njit(cache=True, inline="always", fastmath={"contract"})
def camera_tuple(R, t, intr, d, r2_max, c):  # pragma: no cover - numba
    """Camera c of the stacked :func:`kernel_params` (R (C,3,3), t (C,3), intr (C,4), d (C,8),
    r2_max (C,)) as 25 scalars for :func:`project_xyz`: read once before a loop over points, so the
    loop holds them in registers and vectorises."""
    return (R[c, 0, 0], R[c, 0, 1], R[c, 0, 2], R[c, 1, 0], R[c, 1, 1], R[c, 1, 2], R[c, 2, 0], R[c, 2, 1],
            R[c, 2, 2], t[c, 0], t[c, 1], t[c, 2], intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], d[c, 0], d[c, 1],
            d[c, 2], d[c, 3], d[c, 4], d[c, 5], d[c, 6], d[c, 7], r2_max[c])


@njit(cache=True, inline="always", fastmath={"contract"})
def project_xyz(X, Y, Z, cam):  # pragma: no cover - numba
    """One world point through the OpenCV model of ``cam`` (:func:`camera_tuple`): returns (u, v,
    z_C, valid), u and v NaN where not valid. Branch-free: an invalid point computes on stand-ins
    (depth 1, the centre) that cannot divide by zero, so that a loop over points vectorises; a
    valid point's arithmetic is the model's, operation for operation."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2, fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6, r2m = cam
    xc = r00 * X + r01 * Y + r02 * Z + t0
    yc = r10 * X + r11 * Y + r12 * Z + t1
    zc = r20 * X + r21 * Y + r22 * Z + t2
    ok = (zc > MIN_DEPTH) & (abs(xc) < np.inf) & (abs(yc) < np.inf)
    zs = zc if ok else 1.0
    x = xc / zs
    y = yc / zs
    r2 = x * x + y * y
    ok = ok & (r2 <= r2m)  # False for a NaN r2 too
    x = x if ok else 0.0
    y = y if ok else 0.0
    r2 = r2 if ok else 0.0
    radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xy = x * y
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    return (fx * xd + cx if ok else np.nan), (fy * yd + cy if ok else np.nan), zc, ok


@njit(cache=True, inline="always", fastmath={"contract"})
def project_point(X, Y, Z, R, t, fx, fy, cx, cy, d, r2_max):  # pragma: no cover - numba
    """One world point through the OpenCV model: returns (u, v, z_C, valid); shared by kernels
    (:func:`project_xyz` with camera arrays R (3, 3), t (3,), d (8,))."""
    cam = (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2], t[0], t[1], t[2], fx, fy,
           cx, cy, d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], r2_max)
    return project_xyz(X, Y, Z, cam)


@njit(cache=True, fastmath={"contract"})
def _project_kernel(P, R, t, fx, fy, cx, cy, d, r2_max, uv, valid):  # pragma: no cover - numba
    for i in range(P.shape[0]):
        u, v, _, ok = project_point(P[i, 0], P[i, 1], P[i, 2], R, t, fx, fy, cx, cy, d, r2_max)
        uv[i, 0] = u
        uv[i, 1] = v
        valid[i] = ok


@njit(cache=True, fastmath={"contract"})
def _project_many_kernel(P, R, t, intr, d, r2_max, uv):  # pragma: no cover - numba
    N, J = P.shape[0], P.shape[1]
    for n in range(N):
        for c in range(R.shape[0]):
            for j in range(J):
                u, v, _, _ok = project_point(P[n, j, 0], P[n, j, 1], P[n, j, 2], R[c], t[c], intr[c, 0], intr[c, 1],
                                            intr[c, 2], intr[c, 3], d[c], r2_max[c])
                uv[n, c, j, 0] = u
                uv[n, c, j, 1] = v


def project_to_cameras(cameras, points_W) -> np.ndarray:
    """World points (N, J, 3) into every camera at once: (N, C, J, 2) pixels, NaN where a point
    cannot be projected (numba; the same model as :meth:`Camera.project`). For hot loops (the
    keypoint term of every particle): the points are not checked beyond their shape."""
    P = np.ascontiguousarray(points_W, dtype=np.float64)
    if P.ndim != 3 or P.shape[-1] != 3:
        raise ValueError(f"points_W: expected shape (N, J, 3), got {P.shape}")
    R, t, intr, d, r2 = kernel_params(cameras)
    uv = np.empty((P.shape[0], R.shape[0], P.shape[1], 2))
    _project_many_kernel(P, R, t, intr, d, r2, uv)
    return uv


_KERNEL_PARAMS: dict = {}


def kernel_params(cameras) -> tuple:
    """Stacked camera parameters for numba kernels: R (C,3,3), t (C,3), fx fy cx cy (C,4), d (C,8), r2_max (C,).

    Cameras are immutable, so the stack of the same camera objects is built once (the tracker
    asks on every energy call) and returned read-only."""
    cams = tuple(cameras)
    key = tuple(map(id, cams))
    hit = _KERNEL_PARAMS.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], cams)):
        return hit[1]
    out = _stack_kernel_params(cams)
    for a in out:
        a.setflags(write=False)
    if len(_KERNEL_PARAMS) >= 32:
        _KERNEL_PARAMS.clear()
    _KERNEL_PARAMS[key] = (cams, out)  # holds the cameras, so their ids stay theirs
    return out


def _stack_kernel_params(cameras) -> tuple:
    R = np.ascontiguousarray(np.stack([c.R_CW for c in cameras]))
    t = np.ascontiguousarray(np.stack([c.t_CW for c in cameras]))
    intr = np.array([[c.fx, c.fy, c.cx, c.cy] for c in cameras])
    d = np.ascontiguousarray(np.stack([_dist8(c.dist) for c in cameras]))
    r2 = np.array([c.max_r2 for c in cameras], dtype=np.float64)
    return R, t, intr, d, r2


def _as_int_size(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name}: expected a positive integer (pixels), got {value!r}")
    if value <= 0:
        raise ValueError(f"{name}: expected a positive integer (pixels), got {value!r}")
    return int(value)


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera: OpenCV intrinsics + distortion, image size and world-to-camera pose.

    Fields:
        name: camera name (unique within a calibration).
        width, height: image size in pixels (the size ``K`` refers to).
        K: (3, 3) intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels, no skew.
        dist: distortion ``(k1, k2, p1, p2, k3[, k4, k5, k6])``; 4 coefficients get ``k3 = 0``;
            ``None`` or empty means no distortion. Stored as 5 or 8 values.
        R_CW: (3, 3) rotation world -> camera.
        t_CW: (3,) translation world -> camera, metres: ``x_C = R_CW @ x_W + t_CW``.
        fps: frame rate (Hz) of the camera's video, or ``None`` if unknown.

    Convention: ``t_CW`` is *not* the camera position; that is :attr:`center_W`.
    Arrays are stored as read-only float64 copies; use :func:`dataclasses.replace`,
    :meth:`with_pose` or :meth:`scaled` to derive a changed camera.
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    R_CW: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_CW: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fps: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        set_ = functools.partial(object.__setattr__, self)
        set_("width", _as_int_size(self.width, "width"))
        set_("height", _as_int_size(self.height, "height"))
        set_("K", _readonly(_check_K(self.K)))
        set_("dist", _readonly(_check_dist(self.dist)))
        R = check_matrices(self.R_CW, "R_CW")
        if R.shape != (3, 3):
            raise ValueError(f"R_CW: expected shape (3, 3), got {R.shape}")
        if not bool(is_rotation_matrix(R, tol=_ROTATION_TOL)):
            err = float(np.abs(R.T @ R - np.eye(3)).max())
            raise ValueError(
                f"R_CW: expected a rotation matrix (R^T R = I, det = +1, tol {_ROTATION_TOL:g}), got max |R^T R - I| = "
                f"{err:.3g}, det = {np.linalg.det(R):.6g}"
            )
        # Re-orthonormalise only what needs it, so an exact rotation read from a file stays bit-identical.
        set_("R_CW", _readonly(R if bool(is_rotation_matrix(R, tol=1e-13)) else project_to_so3(R)))
        t = check_vectors(self.t_CW, "t_CW")
        if t.shape != (3,):
            raise ValueError(f"t_CW: expected shape (3,), got {t.shape}")
        set_("t_CW", _readonly(t))
        if self.fps is not None:
            set_("fps", check_positive(self.fps, "fps"))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def look_at(cls, name: str, width: int, height: int, K, eye_W, target_W, up_W=(0.0, 0.0, 1.0), *,
                dist=None, fps: float | None = None) -> Camera:
        """A camera at ``eye_W`` looking at ``target_W``, image "up" towards ``up_W`` (default +Z).

        The optical axis ``z_C`` points from eye to target, ``x_C = z_C x up`` (right) and
        ``y_C = z_C x x_C`` (down). Raises ValueError if ``up_W`` is parallel to the view direction.
        """
        eye = check_vectors(eye_W, "eye_W")
        target = check_vectors(target_W, "target_W")
        up = check_vectors(up_W, "up_W")
        fwd = target - eye
        n = np.linalg.norm(fwd)
        if n <= 1e-12:
            raise ValueError("look_at: eye_W and target_W coincide; the view direction is undefined")
        z = fwd / n
        x = np.cross(z, up)
        nx = np.linalg.norm(x)
        if nx <= 1e-9 * max(float(np.linalg.norm(up)), 1e-300):
            raise ValueError(f"look_at: up_W {up.tolist()} is parallel to the view direction {z.tolist()}")
        x /= nx
        y = np.cross(z, x)
        R_CW = np.stack([x, y, z])  # rows are the camera axes in W
        return cls(name, width, height, K, dist, R_CW, -R_CW @ eye, fps)

    # ------------------------------------------------------------------ properties
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels, the order OpenCV uses for image sizes."""
        return (self.width, self.height)

    @property
    def R_WC(self) -> np.ndarray:
        """(3, 3) camera -> world rotation; its columns are the camera axes (right, down, forward) in W."""
        return self.R_CW.T

    @property
    def center_W(self) -> np.ndarray:
        """(3,) camera centre (optical centre) in W, metres: ``-R_CW.T @ t_CW``."""
        return -self.R_CW.T @ self.t_CW

    @property
    def optical_axis_W(self) -> np.ndarray:
        """(3,) unit viewing direction (+z_C) in W."""
        return self.R_CW[2].copy()

    @property
    def T_CW(self) -> np.ndarray:
        """(4, 4) world -> camera pose."""
        return make_transform(self.R_CW, self.t_CW)

    @property
    def T_WC(self) -> np.ndarray:
        """(4, 4) camera -> world pose (its translation is :attr:`center_W`)."""
        return make_transform(self.R_WC, self.center_W)

    @property
    def P(self) -> np.ndarray:
        """(3, 4) pinhole projection matrix ``K [R_CW | t_CW]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R_CW, self.t_CW[:, None]])

    @property
    def rvec(self) -> np.ndarray:
        """(3,) Rodrigues vector of ``R_CW`` (OpenCV's ``rvec``)."""
        return cv2.Rodrigues(np.ascontiguousarray(self.R_CW))[0].reshape(3)

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    @functools.cached_property
    def max_r2(self) -> float:
        """Squared normalised radius ``(x/z)^2 + (y/z)^2`` up to which the radial distortion is monotonic."""
        return _radial_r2_limit(_dist8(self.dist))

    # ------------------------------------------------------------------ transforms
    def world_to_camera(self, points_W) -> np.ndarray:
        """(..., 3) points in W -> (..., 3) in C (metres)."""
        P = check_vectors(points_W, "points_W")
        return P @ self.R_CW.T + self.t_CW

    def camera_to_world(self, points_C) -> np.ndarray:
        """(..., 3) points in C -> (..., 3) in W (metres)."""
        P = check_vectors(points_C, "points_C")
        return (P - self.t_CW) @ self.R_CW

    # ------------------------------------------------------------------ projection
    def project_with_mask(self, points_W) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels, with distortion.

        points_W: (..., 3) metres in W (NaN allowed: gives an invalid point).
        Returns ``(uv, valid)``: ``uv`` (..., 2) pixels (NaN where not valid) and ``valid`` (...) bool,
        False for points behind the camera (``z_C <= MIN_DEPTH``) or outside the distortion's
        monotonic radius (:attr:`max_r2`). ``valid`` does not test the image bounds (see :meth:`in_image`).
        """
        P = check_vectors(points_W, "points_W", finite=False)
        batch = P.shape[:-1]
        flat = np.ascontiguousarray(P.reshape(-1, 3))
        n = flat.shape[0]
        if n >= _NUMBA_MIN_POINTS:
            uv = np.empty((n, 2))
            valid = np.empty(n, dtype=np.bool_)
            _project_kernel(flat, np.ascontiguousarray(self.R_CW), np.ascontiguousarray(self.t_CW), self.fx, self.fy,
                            self.cx, self.cy, _dist8(self.dist), self.max_r2, uv, valid)
        else:
            with np.errstate(invalid="ignore"):
                Pc = flat @ self.R_CW.T + self.t_CW
            uv, valid = project_points_reference(Pc, self.K, self.dist, self.max_r2)
        return uv.reshape(batch + (2,)), valid.reshape(batch)

    def project_numpy(self, points_W) -> np.ndarray:
        """:meth:`project` by the NumPy reference at any batch size: for one-off work in a process that
        has not loaded the numba kernel (its first call there compiles or loads it, which costs more
        than projecting tens of thousands of points in NumPy)."""
        P = check_vectors(points_W, "points_W", finite=False)
        with np.errstate(invalid="ignore"):
            Pc = P @ self.R_CW.T + self.t_CW
        return project_points_reference(Pc, self.K, self.dist, self.max_r2)[0]

    def project(self, points_W) -> np.ndarray:
        """(..., 3) world points -> (..., 2) pixels; NaN for points that cannot be projected.

        Same as :meth:`project_with_mask` without the mask. Convention: OpenCV pixel coordinates
        (top-left pixel centre at (0, 0)); matches ``cv2.projectPoints(points_W, rvec, t_CW, K, dist)``
        for every valid point.
        """
        return self.project_with_mask(points_W)[0]

    def in_image(self, uv, margin: float = 0.0) -> np.ndarray:
        """(...) bool: pixel ``uv`` (..., 2) lies inside the image, ``margin`` pixels in from its border.

        The image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``; NaN is outside.
        """
        uv = check_vectors(uv, "uv", dim=2, finite=False)
        u, v = uv[..., 0], uv[..., 1]
        lo = -0.5 + margin
        return (u >= lo) & (u <= self.width - 0.5 - margin) & (v >= lo) & (v <= self.height - 0.5 - margin)

    # ------------------------------------------------------------------ back-projection
    def undistort_points(self, uv) -> np.ndarray:
        """Distorted pixels (..., 2) -> undistorted normalised coordinates ``(x_C / z_C, y_C / z_C)`` (..., 2).

        Inverts the distortion by OpenCV's iteration (``cv2.undistortPoints``) run to convergence.
        NaN pixels give NaN.
        """
        uv = check_vectors(uv, "uv", dim=2, finite=False)
        batch = uv.shape[:-1]
        flat = uv.reshape(-1, 2)
        out = np.full(flat.shape, np.nan)
        ok = np.all(np.isfinite(flat), axis=-1)
        if ok.any():
            src = np.ascontiguousarray(flat[ok]).reshape(-1, 1, 2)
            if self.has_distortion:
                dst = cv2.undistortPoints(src, self.K, self.dist, criteria=_UNDISTORT_CRITERIA)
                out[ok] = dst.reshape(-1, 2)
            else:
                out[ok] = (src.reshape(-1, 2) - [self.cx, self.cy]) / [self.fx, self.fy]
        return out.reshape(batch + (2,))

    def undistort_pixels(self, uv) -> np.ndarray:
        """Distorted pixels (..., 2) -> pixels of the ideal (distortion-free) camera with the same ``K``."""
        xy = self.undistort_points(uv)
        return np.stack([self.fx * xy[..., 0] + self.cx, self.fy * xy[..., 1] + self.cy], axis=-1)

    def rays_C(self, uv) -> np.ndarray:
        """Pixels (..., 2) -> unit ray directions (..., 3) in C (z > 0)."""
        xy = self.undistort_points(uv)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def rays_W(self, uv) -> np.ndarray:
        """Pixels (..., 2) -> unit ray directions (..., 3) in W; the rays start at :attr:`center_W`."""
        return self.rays_C(uv) @ self.R_CW

    def unproject(self, uv, depth) -> np.ndarray:
        """Pixels (..., 2) and depths (...) -> points (..., 3) in W.

        Convention: ``depth`` is ``z_C`` (distance along the optical axis, metres), as in a depth map,
        not the distance along the ray. ``project(unproject(uv, d)) == uv`` for valid pixels.
        """
        xy = self.undistort_points(uv)
        depth = as_float_array(depth, "depth")
        try:
            z = np.broadcast_to(depth, xy.shape[:-1])
        except ValueError:
            raise ValueError(f"depth: shape {depth.shape} does not broadcast to the pixels' batch {xy.shape[:-1]}") from None
        Pc = np.concatenate([xy * z[..., None], z[..., None]], axis=-1)
        return (Pc - self.t_CW) @ self.R_CW

    # ------------------------------------------------------------------ derived cameras
    def with_pose(self, R_CW, t_CW) -> Camera:
        """The same intrinsics at another world-to-camera pose."""
        return dataclasses.replace(self, R_CW=R_CW, t_CW=t_CW)

    def resized(self, width: int, height: int) -> Camera:
        """The camera for the image resized to ``width`` x ``height`` (as ``cv2.resize(img, (width, height))``).

        Convention: pixel centres map as ``u' = (u + 0.5) * sx - 0.5`` with ``sx = width / self.width``
        (OpenCV's resize), so ``cx' = (cx + 0.5) sx - 0.5`` and ``fx' = fx sx``; the same for ``v``.
        Distortion is unchanged (it acts on normalised coordinates).
        """
        width = _as_int_size(width, "width")
        height = _as_int_size(height, "height")
        sx = width / self.width
        sy = height / self.height
        K = intrinsic_matrix(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)
        return dataclasses.replace(self, width=width, height=height, K=K)

    def scaled(self, factor: float) -> Camera:
        """The camera at a working resolution ``factor`` times the full one (e.g. 0.5 for half size).

        The new size is ``round(width * factor)`` x ``round(height * factor)``; see :meth:`resized` for how
        ``K`` changes (the per-axis scale is the rounded size over the old one).
        """
        f = check_positive(factor, "factor")
        w = max(1, int(round(self.width * f)))
        h = max(1, int(round(self.height * f)))
        return self.resized(w, h)

    def is_close(self, other: Camera, *, atol: float = 1e-9) -> bool:
        """True if ``other`` has the same name, size and fps and all parameters agree within ``atol``."""
        if not isinstance(other, Camera):
            return False
        return (
            self.name == other.name
            and self.size == other.size
            and (self.fps == other.fps or (self.fps is not None and other.fps is not None
                                           and abs(self.fps - other.fps) <= atol))
            and np.allclose(self.K, other.K, rtol=0, atol=atol)
            and np.allclose(_dist8(self.dist), _dist8(other.dist), rtol=0, atol=atol)
            and np.allclose(self.R_CW, other.R_CW, rtol=0, atol=atol)
            and np.allclose(self.t_CW, other.t_CW, rtol=0, atol=atol)
        )

    def __repr__(self) -> str:
        return (f"Camera(name={self.name!r}, size={self.width}x{self.height}, fx={self.fx:.2f}, fy={self.fy:.2f}, "
                f"cx={self.cx:.2f}, cy={self.cy:.2f}, center_W={np.round(self.center_W, 4).tolist()}, fps={self.fps})")


def triangulate(cameras: Sequence[Camera], uv) -> np.ndarray:
    """Linear (DLT) triangulation of points seen by several cameras.

    cameras: ``n`` cameras; uv: (..., n, 2) distorted pixels, NaN where a camera has no observation.
    Returns (..., 3) points in W (metres); NaN where fewer than two cameras observe the point.
    The pixels are undistorted first and the DLT is solved in normalised coordinates (well
    conditioned without extra scaling); it minimises an algebraic error, not the reprojection error.
    """
    cams = list(cameras)
    uv = check_vectors(uv, "uv", dim=2, finite=False)
    if uv.ndim < 2 or uv.shape[-2] != len(cams):
        raise ValueError(f"uv: expected shape (..., {len(cams)}, 2) for {len(cams)} cameras, got {uv.shape}")
    batch = uv.shape[:-2]
    flat = uv.reshape(-1, len(cams), 2)
    xy = np.stack([c.undistort_points(flat[:, i]) for i, c in enumerate(cams)], axis=1)  # (N, n, 2)
    Rt = np.stack([np.hstack([c.R_CW, c.t_CW[:, None]]) for c in cams])  # (n, 3, 4)
    ok = np.all(np.isfinite(xy), axis=-1)  # (N, n)
    xs = np.where(ok, xy[..., 0], 0.0)[..., None]
    ys = np.where(ok, xy[..., 1], 0.0)[..., None]
    rows_u = xs * Rt[None, :, 2] - Rt[None, :, 0]
    rows_v = ys * Rt[None, :, 2] - Rt[None, :, 1]
    A = np.concatenate([rows_u, rows_v], axis=1) * np.concatenate([ok, ok], axis=1)[..., None]  # (N, 2n, 4)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1]
    with np.errstate(invalid="ignore", divide="ignore"):
        pts = X[:, :3] / X[:, 3:4]
    pts[ok.sum(axis=1) < 2] = np.nan
    return pts.reshape(batch + (3,))


def _look_point(cameras: Sequence[Camera]) -> np.ndarray | None:
    """The world point (3,) nearest, in least squares, to the optical axes of ``cameras`` (at least
    two): where they look. None where the axes are near parallel or the point is not in front of
    every one of them (then they do not agree on where the subject is)."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for c in cameras:
        d = c.optical_axis_W
        M = np.eye(3) - np.outer(d, d)
        A += M
        b += M @ c.center_W
    if np.linalg.cond(A) > 1e6:
        return None
    P = np.linalg.solve(A, b)
    if any((c.R_CW @ P + c.t_CW)[2] <= 0 for c in cameras):
        return None
    return P


def calibration_warnings(cameras: Sequence[Camera]) -> list[str]:
    """What cannot be right in a set of calibrated cameras, one line per problem naming the camera:

    - the principal point ``(cx, cy)`` off the image (``-0.5..width - 0.5``, ``-0.5..height - 0.5``);
    - radial distortion that folds back (stops increasing with the radius) inside the image area:
      part of the image would show two places of the world at once (a diverged calibration);
    - a camera behind the subject: the point where the other cameras look (their optical axes'
      least-squares meeting point, with 2 or more others; with 2 cameras in all, where the two
      look) has a depth <= 0 in it (a pose inverted, e.g. camera-to-world read as world-to-camera).

    Returns an empty list for a plausible set. Nothing is raised: the caller warns.
    """
    cams = list(cameras)
    out = []
    for c in cams:
        W, H = c.size
        if not (-0.5 <= c.cx <= W - 0.5 and -0.5 <= c.cy <= H - 0.5):
            out.append(f"camera {c.name!r}: the principal point ({c.cx:.1f}, {c.cy:.1f}) px is off its {W}x{H} "
                       f"image: K is of another image size or wrong")
        d8 = _dist8(c.dist)
        r2 = _radial_r2_limit(d8)
        if math.isfinite(r2):
            k1, k2, _, _, k3, k4, k5, k6 = d8
            num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
            r_fold = math.sqrt(r2) * num / den  # the largest distorted radius the model reaches
            u = np.array([-0.5, W - 0.5])
            v = np.array([-0.5, H - 0.5])
            r_corner = float(np.hypot(*np.meshgrid((u - c.cx) / c.fx, (v - c.cy) / c.fy)).max())
            if r_fold < r_corner:
                out.append(f"camera {c.name!r}: its distortion {np.round(c.dist, 4).tolist()} folds back at "
                           f"{r_fold / r_corner:.0%} of the way to the image corners: the image beyond cannot be "
                           f"modelled (a diverged calibration?)")
    if len(cams) >= 2:
        for k, c in enumerate(cams):
            others = cams[:k] + cams[k + 1:] if len(cams) >= 3 else cams
            P = _look_point(others) if len(cams) >= 3 else _look_point_pair(cams)
            if P is None:
                continue
            z = float((c.R_CW @ P + c.t_CW)[2])
            if z <= 0:
                out.append(f"camera {c.name!r}: the subject is behind it: where the other cameras look, "
                           f"{np.round(P, 2).tolist()} m in W, is at depth {z:.2f} m (its pose inverted, or of "
                           f"another world frame?)")
    return out


def _look_point_pair(cameras: Sequence[Camera]) -> np.ndarray | None:
    """Two cameras: the midpoint of the shortest segment between their optical axes, unchecked for
    depth (the check is the caller's); None for near-parallel axes."""
    a, b = cameras[0], cameras[1]
    d1, d2 = a.optical_axis_W, b.optical_axis_W
    w = a.center_W - b.center_W
    B = float(d1 @ d2)
    den = 1.0 - B * B
    if den < 1e-9:
        return None
    s = (B * (d2 @ w) - (d1 @ w)) / den
    t = ((d2 @ w) - B * (d1 @ w)) / den
    return 0.5 * (a.center_W + s * d1 + b.center_W + t * d2)
