"""Virtual IMUs: the orientations, specific forces and angular rates that sensors strapped to a
moving body model would measure.

:func:`virtual_orientations` is exact per pose. :func:`virtual_imu` turns a pose trajectory into
full IMU streams: the poses are interpolated by a C2 cubic spline per DoF (rotational DoFs are
unwrapped first: an angle and the angle + 2 pi give the same rotation, so the spline never spins
through a wrap), and the sensor motion is differentiated *analytically* along the kinematic tree
(velocity and acceleration recursion of a serial chain, the derivative of the product of
exponentials), so there is no finite-difference error. Every sample is one consistent rigid
motion of the whole body: integrating ``gyr_S`` reproduces ``R_IS`` and double-integrating
``R_WS @ acc_S + g`` reproduces the sensor positions, up to the integrator's own error.

Why a spline in pose space rather than per-sensor rotation and position splines: the sensor
stays rigidly on its segment between samples (its lever arm is part of the motion), and sensors
on different segments move consistently.

Convention: ``R_WI @ R_IS = R_WB @ R_BS`` (docs/design.md §3); ``acc_S`` is the specific force
``R_WS^T (a_W - g_W)`` with ``g_W = (0, 0, -9.81)`` m/s^2, so a sensor at rest with ``z_S`` up
reads ``(0, 0, +9.81)``; ``gyr_S = vee(R_WS^T dR_WS/dt)`` is the angular velocity of ``S`` in
``S`` (rad/s): a rotation about ``+z_S`` at +1 rad/s reads ``(0, 0, +1)``. Both are independent
of ``R_WI``. Times in seconds, positions in metres.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from vimocap._validate import check_matrices, check_unique_names
from vimocap._validate import readonly as _readonly
from vimocap.body.fk import forward_kinematics
from vimocap.body.model import BodyModel
from vimocap.body.trajectory import PoseTrajectory
from vimocap.geometry.quaternions import matrix_to_quat
from vimocap.geometry.rotations import exp_so3, is_rotation_matrix
from vimocap.sensors.placement import ImuPlacement, check_placements

logger = logging.getLogger(__name__)

__all__ = [
    "GRAVITY_W",
    "STANDARD_GRAVITY",
    "ImuSignals",
    "sensor_poses",
    "virtual_orientations",
    "virtual_imu",
    "virtual_imu_from_derivatives",
]

#: Magnitude of gravity, m/s^2 (docs/design.md §1).
STANDARD_GRAVITY = 9.81
#: Gravity in the world ``W`` (and in ``I``), m/s^2.
GRAVITY_W = np.array([0.0, 0.0, -STANDARD_GRAVITY])
GRAVITY_W.setflags(write=False)

_ROTATION_TOL = 1e-6


def _check_R_WI(R_WI, *, warn_tilt: bool = True) -> np.ndarray:
    if R_WI is None:
        return np.eye(3)
    R = check_matrices(R_WI, "R_WI")
    if R.shape != (3, 3):
        raise ValueError(f"R_WI: expected one (3, 3) rotation, got shape {R.shape}")
    if not is_rotation_matrix(R, tol=_ROTATION_TOL):
        raise ValueError(f"R_WI: expected a rotation matrix (R^T R = I, det +1 within {_ROTATION_TOL:g}), "
                         f"got {R.tolist()}")
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(R[2, 2])))))
    if warn_tilt and tilt > 1.0:
        logger.warning("R_WI tilts the IMU frame's z axis by %.2f deg from the world's: gravity is along -z in "
                       "both only when R_WI is a rotation about z (docs/design.md §1)", tilt)
    return R


# ----------------------------------------------------------------------------- signals
@dataclass(frozen=True, eq=False)
class ImuSignals:
    """Synchronous streams of ``n`` IMUs over ``T`` samples (validated, read-only arrays).

    times: (T,) seconds, strictly increasing.
    names: (n,) sensor names (unique), the order of the sensor axis.
    R_IS: (T, n, 3, 3) sensor orientations, sensor frame ``S`` to the IMU global frame ``I``
        (rotations within 1e-6).
    acc_S: (T, n, 3) specific force in ``S``, m/s^2 (``R_WS^T (a_W - g_W)``: +9.81 up at rest).
    gyr_S: (T, n, 3) angular velocity of ``S`` in ``S``, rad/s.
    R_WI: (3, 3) the ``I`` to ``W`` rotation the streams were made with (ground truth of
        virtual data), or None (unknown, e.g. real recordings).
    p_W: (T, n, 3) ground-truth sensor positions in ``W``, metres, or None. Not a measurement:
        noise models leave it alone.
    q_IS_wxyz: (T, n, 4) derived from ``R_IS`` (not an argument): unit quaternions (w, x, y, z),
        ``w >= 0`` at the first sample, then sign-continuous in time (``q_t . q_{t-1} >= 0``).

    Convention: ``R_WS = R_WI @ R_IS``; ``acc_S`` and ``gyr_S`` do not depend on ``R_WI``.
    Use :func:`dataclasses.replace` to change fields (``q_IS_wxyz`` is recomputed).
    """

    times: np.ndarray
    names: tuple[str, ...]
    R_IS: np.ndarray
    acc_S: np.ndarray
    gyr_S: np.ndarray
    R_WI: np.ndarray | None = None
    p_W: np.ndarray | None = None
    q_IS_wxyz: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        t = np.array(self.times, dtype=np.float64)
        if t.ndim != 1 or t.shape[0] < 1:
            raise ValueError(f"times: expected shape (T,) with T >= 1, got {t.shape}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("times: expected finite, strictly increasing seconds")
        if isinstance(self.names, str):
            raise ValueError(f"names: expected a sequence of sensor names, got the string {self.names!r}")
        names = tuple(self.names)
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"names: expected one or more non-empty strings, got {list(names)}")
        check_unique_names(names, "names")
        T, n = t.shape[0], len(names)
        arrays: dict[str, np.ndarray | None] = {}
        for f, trailing in (("R_IS", (3, 3)), ("acc_S", (3,)), ("gyr_S", (3,)), ("p_W", (3,))):
            v = getattr(self, f)
            if v is None and f == "p_W":
                arrays[f] = None
                continue
            try:
                a = np.array(v, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{f}: expected a numeric array, got {type(v).__name__} ({exc})") from None
            want = (T, n) + trailing
            if a.shape != want:
                raise ValueError(f"{f}: expected shape {want} (T samples, n sensors), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{f}: expected finite values, found NaN or inf")
            arrays[f] = a
        ok = is_rotation_matrix(arrays["R_IS"], tol=_ROTATION_TOL)
        if not np.all(ok):
            first = tuple(int(i) for i in np.argwhere(~ok)[0])
            raise ValueError(f"R_IS: expected rotation matrices (within {_ROTATION_TOL:g}), "
                             f"got a non-rotation at (sample, sensor) {first}")
        R_WI = None if self.R_WI is None else _readonly(_check_R_WI(self.R_WI, warn_tilt=False))
        t.setflags(write=False)
        set_(self, "times", t)
        set_(self, "names", names)
        for f, arr in arrays.items():
            if arr is not None:
                arr.setflags(write=False)
            set_(self, f, arr)
        set_(self, "R_WI", R_WI)
        q = matrix_to_quat(arrays["R_IS"])
        if T > 1:
            dots = np.sum(q[1:] * q[:-1], axis=-1)
            flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
            q[1:] *= flips[..., None]
        q.setflags(write=False)
        set_(self, "q_IS_wxyz", q)

    @property
    def n_samples(self) -> int:
        return int(self.times.shape[0])

    @property
    def n_sensors(self) -> int:
        return len(self.names)

    @property
    def rate_hz(self) -> float:
        """Mean sample rate, Hz (nan for a single sample)."""
        T = self.n_samples
        return (T - 1) / float(self.times[-1] - self.times[0]) if T > 1 else math.nan

    def index(self, name: str) -> int:
        """Position of sensor ``name`` on the sensor axis."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"name: unknown sensor {name!r}; known: {', '.join(self.names)}") from None

    def select(self, names: Sequence[str]) -> ImuSignals:
        """The streams of the named sensors only, in the order given."""
        if isinstance(names, str):
            names = [names]
        idx = [self.index(n) for n in names]
        return ImuSignals(self.times, tuple(self.names[i] for i in idx), self.R_IS[:, idx], self.acc_S[:, idx],
                          self.gyr_S[:, idx], self.R_WI, None if self.p_W is None else self.p_W[:, idx])


# ----------------------------------------------------------------------------- orientations
def _resolve(model: BodyModel, placements) -> tuple[tuple[ImuPlacement, ...], np.ndarray, np.ndarray, np.ndarray]:
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    ps = check_placements(model, placements)
    seg = np.array([model.segment_index(p.segment) for p in ps], dtype=np.int64)
    R_BS = np.stack([p.R_BS for p in ps])
    r_B = np.stack([p.position_B for p in ps])
    return ps, seg, R_BS, r_B


def sensor_poses(model: BodyModel, poses, placements) -> tuple[np.ndarray, np.ndarray]:
    """Sensor orientations and positions in the world: ``R_WS = R_WB_k @ R_BS`` (..., n, 3, 3)
    and ``p_W = p_WB_k + R_WB_k @ position_B`` (..., n, 3), metres, for poses (..., D)."""
    _, seg, R_BS, r_B = _resolve(model, placements)
    R_WB, p_WB = forward_kinematics(model, poses)
    R = R_WB[..., seg, :, :]
    return R @ R_BS, p_WB[..., seg, :] + np.einsum("...kij,kj->...ki", R, r_B)


def virtual_orientations(model: BodyModel, poses, placements, R_WI=None) -> np.ndarray:
    """Exact sensor readings ``R_IS = R_WI^T @ R_WB_k(x) @ R_BS`` for poses (..., D).

    placements: sequence of :class:`ImuPlacement` (segments of ``model``). R_WI: (3, 3) rotation
    from the IMU global frame to the world, default identity (the paper's setting).
    Returns (..., n_sensors, 3, 3).
    """
    R0 = _check_R_WI(R_WI)
    R_WS, _ = sensor_poses(model, poses, placements)
    return R0.T @ R_WS


# ----------------------------------------------------------------------------- kinematics
def _chain_motion(model: BodyModel, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray):
    """Orientation, origin, angular velocity/acceleration and linear velocity/acceleration of
    every segment (world frame) for poses x (N, D) moving with rates xd and accelerations xdd.

    Returns R_WB (N, S, 3, 3), c (N, S, 3), omega (N, S, 3), alpha (N, S, 3), v (N, S, 3),
    a (N, S, 3). Recursion along the product of exponentials: the current world axis of DoF j is
    ``u_j = M_(before j) w_j`` and turns with the angular velocity before it, so
    ``omega += xd_j u_j`` and ``alpha += xdd_j u_j + omega_before x (xd_j u_j)``; a child's joint
    centre is ``c_parent + M_parent @ offset``.
    """
    N = x.shape[0]
    S = model.n_segments
    R_out = np.empty((N, S, 3, 3))
    c_out = np.empty((N, S, 3))
    w_out = np.empty((N, S, 3))
    al_out = np.empty((N, S, 3))
    v_out = np.empty((N, S, 3))
    a_out = np.empty((N, S, 3))
    M_seg = np.empty((N, S, 3, 3))
    for k, info in enumerate(model.joints):
        p = info.parent_segment
        if p < 0:
            M = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
            c = np.broadcast_to(model.zero_centres[k], (N, 3)).copy()
            v = np.zeros((N, 3))
            a = np.zeros((N, 3))
            w = np.zeros((N, 3))
            al = np.zeros((N, 3))
            for d in info.dofs:
                if not model.dof_is_rotation[d]:
                    ax = model.dof_axis[d]
                    c += x[:, d, None] * ax
                    v += xd[:, d, None] * ax
                    a += xdd[:, d, None] * ax
        else:
            M = M_seg[:, p].copy()
            off = M @ model.segments[k].offset
            w, al = w_out[:, p], al_out[:, p]
            c = c_out[:, p] + off
            v = v_out[:, p] + np.cross(w, off)
            a = a_out[:, p] + np.cross(al, off) + np.cross(w, np.cross(w, off))
            w, al = w.copy(), al.copy()
        for d in info.rotation_dofs:
            u = M @ model.dof_axis[d]
            du = xd[:, d, None] * u
            al = al + xdd[:, d, None] * u + np.cross(w, du)
            w = w + du
            M = M @ exp_so3(x[:, d, None] * model.dof_axis[d])
        M_seg[:, k] = M
        R_out[:, k] = M @ model.rest_R_WB[k]
        c_out[:, k] = c
        w_out[:, k] = w
        al_out[:, k] = al
        v_out[:, k] = v
        a_out[:, k] = a
    return R_out, c_out, w_out, al_out, v_out, a_out


def virtual_imu_from_derivatives(model: BodyModel, poses, pose_rates, pose_accelerations, times, placements,
                                 R_WI=None) -> ImuSignals:
    """IMU streams for poses (T, D) with known time derivatives (T, D) (rad/s and m/s for the
    rates, rad/s^2 and m/s^2 for the accelerations) at ``times`` (T,) seconds. Exact (analytic)
    for any smooth pose path: use it when the derivatives are known in closed form;
    :func:`virtual_imu` computes them from a spline through a sampled trajectory.
    """
    ps, seg, R_BS, r_B = _resolve(model, placements)
    R0 = _check_R_WI(R_WI)
    x = model.check_poses(poses)
    xd = model.check_poses(pose_rates, "pose_rates")
    xdd = model.check_poses(pose_accelerations, "pose_accelerations")
    if x.ndim != 2 or xd.shape != x.shape or xdd.shape != x.shape:
        raise ValueError(f"poses, pose_rates, pose_accelerations: expected equal shapes (T, {model.n_dofs}), got "
                         f"{x.shape}, {xd.shape}, {xdd.shape}")
    t = np.asarray(times, dtype=np.float64)
    if t.shape != (x.shape[0],):
        raise ValueError(f"times: expected shape ({x.shape[0]},) (one per pose), got {t.shape}")
    R_WB, c, w, al, _, a = _chain_motion(model, x, xd, xdd)
    R_seg = R_WB[:, seg]
    lever = np.einsum("tkij,kj->tki", R_seg, r_B)
    w_s, al_s = w[:, seg], al[:, seg]
    a_W = a[:, seg] + np.cross(al_s, lever) + np.cross(w_s, np.cross(w_s, lever))
    R_WS = R_seg @ R_BS
    R_St = np.swapaxes(R_WS, -1, -2)
    acc_S = np.einsum("tkij,tkj->tki", R_St, a_W - GRAVITY_W)
    gyr_S = np.einsum("tkij,tkj->tki", R_St, w_s)
    return ImuSignals(t, tuple(p.name for p in ps), R0.T @ R_WS, acc_S, gyr_S, R0, c[:, seg] + lever)


def _trajectory_arrays(model: BodyModel, traj) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(traj, PoseTrajectory):
        traj.check_model(model)
        poses, times = np.asarray(traj.poses), np.asarray(traj.times)
    else:
        try:
            poses, times = traj
        except (TypeError, ValueError):
            raise ValueError(f"traj: expected a PoseTrajectory or a pair (poses (T, D), times (T,)), "
                             f"got {type(traj).__name__}") from None
        poses = model.check_poses(poses)
        try:
            times = np.asarray(times, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"traj times: expected numbers, got {type(times).__name__} ({exc})") from None
        if poses.ndim != 2:
            raise ValueError(f"traj poses: expected shape (T, {model.n_dofs}), got {poses.shape}")
        if times.shape != (poses.shape[0],):
            raise ValueError(f"traj times: expected shape ({poses.shape[0]},) (one per pose), got {times.shape}")
        if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise ValueError("traj times: expected finite, strictly increasing seconds")
    if poses.shape[0] < 2:
        raise ValueError(f"traj: expected at least 2 frames to interpolate, got {poses.shape[0]}")
    return poses, times


def virtual_imu(model: BodyModel, traj, placements, rate_hz: float, R_WI=None) -> ImuSignals:
    """Noise-free IMU streams of sensors on a body moving along a trajectory.

    model: the body model. traj: a :class:`~vimocap.body.PoseTrajectory` of that model, or a
    pair ``(poses (T, D), times (T,))`` with strictly increasing times (T >= 2).
    placements: sequence of :class:`ImuPlacement`. rate_hz: output sample rate, Hz; samples at
    ``times[0] + k / rate_hz`` up to the last frame. R_WI: (3, 3), default identity.

    The poses are interpolated by a not-a-knot cubic spline per DoF (C2: the accelerometer has no
    jumps), rotational DoFs unwrapped first; the spline passes through every frame, so at frame
    times ``R_IS`` is exactly :func:`virtual_orientations`. Derivatives are analytic (see
    :func:`virtual_imu_from_derivatives`).

    Returns :class:`ImuSignals` with ``R_WI`` and the ground-truth positions ``p_W`` filled in.
    """
    poses, times = _trajectory_arrays(model, traj)
    rate = float(rate_hz) if isinstance(rate_hz, (int, float, np.number)) and not isinstance(rate_hz, bool) \
        else math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate_hz: expected a positive sample rate in Hz, got {rate_hz!r}")
    rot = model.dof_is_rotation
    x = np.array(poses, dtype=np.float64)
    unwrapped = np.unwrap(x[:, rot], axis=0)
    if not np.array_equal(unwrapped, x[:, rot]):
        logger.debug("virtual_imu: unwrapped rotational DoFs that jump by more than pi between frames")
    x[:, rot] = unwrapped
    span = float(times[-1] - times[0])
    n = int(math.floor(span * rate + 1e-9)) + 1
    t_out = times[0] + np.arange(n) / rate
    spline = CubicSpline(times, x, axis=0, bc_type="not-a-knot")
    return virtual_imu_from_derivatives(model, spline(t_out), spline(t_out, 1), spline(t_out, 2), t_out, placements,
                                        R_WI)
