"""IMUs strapped on the skin of the MakeHuman body (``vimocap synth --body human``).

Placement (:func:`place_on_skin`): each sensor of the capsule placement
(:func:`vimocap.synth.imus.make_placements`, the true one, with its mounting error) is moved onto
a triangle of the mesh: in the retargeted rest pose of the humanoid (upright, arms down, feet on
the floor) a ray is cast from the sensor's segment axis (limbs: the point at the same fraction
along the MakeHuman joint-to-joint axis as the sensor along the humanoid's; pelvis and chest:
the sensor position scaled by the hip-height ratio about the hips, 15 cm inwards; the sacrum
sensor 6 cm higher, above the gluteal cleft) along the
sensor's outward skin normal ``z_S``; the first triangle of the segment's body parts it leaves
through carries the sensor, at the ray's barycentric hit point. The sensor is turned by the
smallest rotation that lays ``z_S`` onto the triangle's normal (flat on the skin), and keeps that
orientation relative to the triangle's frame ``F = [e1, n x e1, n]`` (``e1`` along the first
edge, ``n`` the outward normal) in every frame: the skin's stretch and twist under linear blend
skinning move it against the bone, like the soft tissue under a real strap.

Signals (:func:`simulate_skin_imus`): orientation ``R_WS = F(t) R_FS``; position the skinned hit
point; acceleration by central differences (step 2 ms) of the position, angular velocity from
the relative rotation over the same step; then :class:`vimocap.sensors.ImuNoise`
(:class:`vimocap.synth.imus.ImuConfig`), then magnetic disturbances and the clock drift of
:class:`SkinImuConfig`.

Convention: ``R_WI @ R_IS = R_WS``; ``acc_S = R_WS^T (a_W - g_W)``; metres, seconds, radians.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from vimocap._validate import as_rng
from vimocap.body import forward_kinematics
from vimocap.body.mesh import skin_vertices
from vimocap.sensors import ImuPlacement, ImuSignals
from vimocap.sensors.virtual import GRAVITY_W
from vimocap.synth.retarget import HumanRetarget, rotation_between, standing_rest_pose

logger = logging.getLogger(__name__)

__all__ = ["SkinImuConfig", "SkinSensor", "place_on_skin", "standing_rest_pose", "sensor_frames",
           "triangle_frames", "magnetic_heading_errors", "simulate_skin_imus", "SEGMENT_PARTS"]

#: Humanoid segment -> the MakeHuman body parts a sensor on it may sit on, and the humanoid joints
#: (from, to) of its axis (None: a torso segment, placed by scaling about the hips).
SEGMENT_PARTS: dict = {
    "pelvis": (("torso",), None),
    "chest": (("torso",), None),
    "head": (("head",), None),
    "r_thigh": (("thigh_r",), ("r_hip", "r_knee", "upperleg01.R", "lowerleg01.R")),
    "l_thigh": (("thigh_l",), ("l_hip", "l_knee", "upperleg01.L", "lowerleg01.L")),
    "r_shank": (("shin_r",), ("r_knee", "r_ankle", "lowerleg01.R", "foot.R")),
    "l_shank": (("shin_l",), ("l_knee", "l_ankle", "lowerleg01.L", "foot.L")),
    "r_foot": (("foot_r",), ("r_heel", "r_toe", None, None)),
    "l_foot": (("foot_l",), ("l_heel", "l_toe", None, None)),
    "r_upper_arm": (("upperarm_r",), ("r_shoulder", "r_elbow", "upperarm01.R", "lowerarm01.R")),
    "l_upper_arm": (("upperarm_l",), ("l_shoulder", "l_elbow", "upperarm01.L", "lowerarm01.L")),
    "r_forearm": (("forearm_r",), ("r_elbow", "r_hand", "lowerarm01.R", "wrist.R")),
    "l_forearm": (("forearm_l",), ("l_elbow", "l_hand", "lowerarm01.L", "wrist.L")),
}

_FD_STEP = 0.002  # s, central differences
#: Torso sensors' ray origins lifted (metres): the sacrum sensor sits above the gluteal cleft (the
#: capsule placement's spot, 4 cm above the hip line, is in the cleft on the mesh).
_TORSO_LIFT = {"pelvis": 0.06}


@dataclass(frozen=True)
class SkinImuConfig:
    """Options of the IMUs on the skin (on top of :class:`vimocap.synth.imus.ImuConfig`).

    magnetic_rate_per_min: magnetic disturbances per sensor per minute (Poisson; 0: none;
    default 1). magnetic_heading_deg: (min, max) peak heading error of one disturbance, degrees
    (sign random; default 5..20). magnetic_duration_s: (min, max) length of one, seconds (a
    raised-cosine bump; default 2..5). clock_drift_ppm: the IMU clock runs fast by this many
    parts per million (negative: slow): sample ``k`` stamped ``k / rate`` is taken at
    ``k / (rate (1 + ppm 1e-6))`` seconds after the first (default 20).
    """

    magnetic_rate_per_min: float = 1.0
    magnetic_heading_deg: tuple[float, float] = (5.0, 20.0)
    magnetic_duration_s: tuple[float, float] = (2.0, 5.0)
    clock_drift_ppm: float = 20.0

    def __post_init__(self) -> None:
        r = self.magnetic_rate_per_min
        if not (isinstance(r, (int, float)) and math.isfinite(r) and 0 <= r <= 60):
            raise ValueError(f"SkinImuConfig.magnetic_rate_per_min: expected 0..60 per minute, got {r!r}")
        for f, lo, hi in (("magnetic_heading_deg", 0.0, 90.0), ("magnetic_duration_s", 0.05, 60.0)):
            v = tuple(getattr(self, f))
            if len(v) != 2 or not all(isinstance(x, (int, float)) and lo <= x <= hi for x in v) or v[0] > v[1]:
                raise ValueError(f"SkinImuConfig.{f}: expected (min, max) with {lo} <= min <= max <= {hi}, got {v!r}")
            object.__setattr__(self, f, (float(v[0]), float(v[1])))
        d = self.clock_drift_ppm
        if not (isinstance(d, (int, float)) and math.isfinite(d) and abs(d) <= 1000):
            raise ValueError(f"SkinImuConfig.clock_drift_ppm: expected -1000..1000 ppm, got {d!r}")


@dataclass(frozen=True, eq=False)
class SkinSensor:
    """A sensor on a body triangle: name, segment (humanoid), role; triangle: index into the
    body's triangles; bary (3,): barycentric weights of the sensor origin; R_FS (3, 3): sensor
    frame in the triangle frame ``F``; R_BS0 (3, 3), position_B0 (3,) m: its mounting in the
    segment frame in the rest pose of :func:`standing_rest_pose` (``R_WB^T R_WS`` there, and the
    origin relative to the segment's joint centre)."""

    name: str
    segment: str
    role: str
    triangle: int
    bary: np.ndarray
    R_FS: np.ndarray
    R_BS0: np.ndarray
    position_B0: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))

    def placement(self) -> ImuPlacement:
        """The rest-pose mounting as an :class:`ImuPlacement` on the humanoid's segment."""
        return ImuPlacement(self.name, self.segment, self.R_BS0, self.position_B0, self.role)


def triangle_frames(P: np.ndarray) -> np.ndarray:
    """Frames (..., 3, 3) of triangles with vertices P (..., 3, 3) (rows: vertices): columns
    ``e1 = unit(v1 - v0)``, ``n x e1``, ``n = unit((v1 - v0) x (v2 - v0))``."""
    e1 = P[..., 1, :] - P[..., 0, :]
    n = np.cross(e1, P[..., 2, :] - P[..., 0, :])
    e1 = e1 / np.linalg.norm(e1, axis=-1, keepdims=True)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    return np.stack([e1, np.cross(n, e1), n], axis=-1)


def _ray_hit(o, d, P):
    """First exit of the ray o + t d (t > 0) through triangles P (T, 3, 3): (index, t, bary) or None."""
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    h = np.cross(d, e2)
    a = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(a) > 1e-12
    f = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
    s = o - P[:, 0]
    u = f * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = f * (q @ d)
    t = f * np.einsum("ij,ij->i", e2, q)
    n = np.cross(e1, e2)
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (n @ d > 0)
    if not np.any(hit):
        return None
    i = np.flatnonzero(hit)[np.argmin(t[hit])]
    return int(i), float(t[i]), np.array([1.0 - u[i] - v[i], u[i], v[i]])


def place_on_skin(retarget: HumanRetarget, placements) -> tuple[SkinSensor, ...]:
    """Sensors of ``placements`` (:class:`ImuPlacement` on the humanoid) moved onto the body mesh
    (see the module docstring). Raises ValueError for a segment without skin parts."""
    model, human = retarget.model, retarget.human
    body = human.body
    x0 = standing_rest_pose(model)
    R, p = forward_kinematics(model, x0[None])
    R, p = R[0], p[0]
    from vimocap.body import joint_positions

    jp = joint_positions(model, x0[None])[0]
    J = {n: jp[i] for i, n in enumerate(model.joint_position_names)}
    rig = retarget.pose(x0[None])
    X = skin_vertices(body.vertices, body.skin_indices, body.skin_weights, rig.transforms)[0]
    tri_part = body.triangle_part
    P_all = X[body.triangles]
    hip = 0.5 * (rig.heads[0, human.bone_index("upperleg01.L")] + rig.heads[0, human.bone_index("upperleg01.R")])
    out = []
    for pl in placements:
        if not isinstance(pl, ImuPlacement):
            raise ValueError(f"placements: expected ImuPlacement items, got {type(pl).__name__}")
        if pl.segment not in SEGMENT_PARTS:
            raise ValueError(f"placements: segment {pl.segment!r} of sensor {pl.name!r} has no skin parts; "
                             f"expected one of {sorted(SEGMENT_PARTS)}")
        parts, axis = SEGMENT_PARTS[pl.segment]
        k = model.segment_index(pl.segment)
        pos_h = p[k] + R[k] @ pl.position_B
        R_WS = R[k] @ pl.R_BS
        out_dir = R_WS[:, 2]
        if axis is None:
            o = hip + retarget.height_scale * (pos_h - J["root"]) - 0.15 * out_dir
            o[2] += _TORSO_LIFT.get(pl.segment, 0.0)
        else:
            j0, j1, b0, b1 = axis
            a, b = J[j0], J[j1]
            f = float(np.clip((pos_h - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0))
            if b0 is None:  # the foot: the same point scaled about the ankle's floor point
                o = pos_h - 0.05 * out_dir
            else:
                h0, h1 = rig.heads[0, human.bone_index(b0)], rig.heads[0, human.bone_index(b1)]
                o = h0 + f * (h1 - h0)
        cand = np.flatnonzero(np.isin(tri_part, [human.part_index(q) for q in parts]))
        hit = _ray_hit(o, out_dir, P_all[cand])
        if hit is None:  # no exit: the candidate triangle nearest to the ray
            c = P_all[cand].mean(axis=1) - o
            dist = np.linalg.norm(c - np.outer(np.maximum(c @ out_dir, 0.0), out_dir), axis=1)
            i = int(np.argmin(dist))
            bary = np.full(3, 1.0 / 3.0)
        else:
            i, _, bary = hit
        tri = int(cand[i])
        F0 = triangle_frames(P_all[tri])
        R_WS_skin = rotation_between(R_WS[:, 2], F0[:, 2]) @ R_WS
        pos = bary @ P_all[tri]
        out.append(SkinSensor(pl.name, pl.segment, pl.role, tri, bary, F0.T @ R_WS_skin, R[k].T @ R_WS_skin,
                              R[k].T @ (pos - p[k])))
    return tuple(out)


def sensor_frames(retarget: HumanRetarget, sensors, poses) -> tuple[np.ndarray, np.ndarray]:
    """Orientations ``R_WS`` (N, n, 3, 3) and positions ``p_W`` (N, n, 3) of skin sensors for
    poses (N, D) (skinning only the sensors' triangles)."""
    body = retarget.human.body
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    vid = body.triangles[[s.triangle for s in sensors]]  # (n, 3)
    flat = vid.reshape(-1)
    T = retarget.pose(poses).transforms
    X = skin_vertices(body.vertices[flat], body.skin_indices[flat], body.skin_weights[flat], T)
    P = X.reshape(poses.shape[0], len(sensors), 3, 3)
    F = triangle_frames(P)
    R_FS = np.stack([s.R_FS for s in sensors])
    bary = np.stack([s.bary for s in sensors])
    return np.einsum("nkij,kjl->nkil", F, R_FS), np.einsum("nkvi,kv->nki", P, bary)


def magnetic_heading_errors(times: np.ndarray, n_sensors: int, config: SkinImuConfig, rng=None):
    """Heading errors (T, n) radians of magnetic disturbances at times (T,) s, and the events
    as a list of dicts (sensor index, start s, duration s, peak deg)."""
    gen = as_rng(rng)
    t = np.asarray(times, dtype=np.float64)
    err = np.zeros((t.size, n_sensors))
    events = []
    span = float(t[-1] - t[0]) if t.size else 0.0
    for j in range(n_sensors):
        k = int(gen.poisson(config.magnetic_rate_per_min * span / 60.0))
        for _ in range(k):
            dur = float(gen.uniform(*config.magnetic_duration_s))
            t0 = float(t[0] + gen.uniform(-0.5 * dur, span - 0.5 * dur))
            peak = float(gen.uniform(*config.magnetic_heading_deg)) * (1 if gen.random() < 0.5 else -1)
            x = (t - t0) / dur
            on = (x > 0) & (x < 1)
            err[on, j] += math.radians(peak) * 0.5 * (1.0 - np.cos(2.0 * math.pi * x[on]))
            events.append({"sensor": j, "start": t0, "duration": dur, "peak_deg": peak})
    return err, events


def simulate_skin_imus(retarget: HumanRetarget, motion, sensors, R_WI: np.ndarray, start: float, n_samples: int,
                       imu_config, skin_config: SkinImuConfig, rng=None):
    """(clean, noisy, info) of skin sensors whose sample 0 is at scene time ``start``.

    ``times`` of both are on the IMU clock (``k / rate``); ``clean`` is noise-free, ``noisy`` has
    the IMU noise, the magnetic heading errors (about the ``I`` frame's vertical) and, like every
    recording, the clock drift (sample ``k`` taken at ``info["scene_times"][k]``). info:
    ``scene_times`` (T,), ``heading_error`` (T, n) rad, ``events``, ``positions_W`` (T, n, 3).
    motion: a :class:`~vimocap.synth.motion.SceneMotion`.
    """
    gen = as_rng(rng)
    rate = float(imu_config.rate_hz)
    k = np.arange(n_samples)
    scene_t = start + k / (rate * (1.0 + 1e-6 * skin_config.clock_drift_ppm))
    h = _FD_STEP
    tt = np.stack([scene_t - h, scene_t, scene_t + h], axis=1)
    R3, p3 = sensor_frames(retarget, sensors, motion.poses_at(tt.reshape(-1)))
    n = len(sensors)
    R3 = R3.reshape(n_samples, 3, n, 3, 3)
    p3 = p3.reshape(n_samples, 3, n, 3)
    R_WS = R3[:, 1]
    a_W = (p3[:, 2] - 2.0 * p3[:, 1] + p3[:, 0]) / (h * h)
    acc = np.einsum("tkji,tkj->tki", R_WS, a_W - GRAVITY_W)
    rel = np.einsum("tkji,tkjl->tkil", R3[:, 0], R3[:, 2])
    gyr = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(n_samples, n, 3) / (2.0 * h)
    R_IS = np.einsum("ji,tkjl->tkil", R_WI, R_WS)
    t_imu = k / rate
    clean = ImuSignals(t_imu, tuple(s.name for s in sensors), R_IS, acc, gyr, R_WI=R_WI, p_W=p3[:, 1])
    noisy = imu_config.noise().apply(clean, gen)
    err, events = magnetic_heading_errors(t_imu, n, skin_config, gen)
    if np.any(err):
        c, s = np.cos(err), np.sin(err)
        Rz = np.zeros(err.shape + (3, 3))
        Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1], Rz[..., 2, 2] = c, -s, s, c, 1.0
        noisy = dataclasses.replace(noisy, R_IS=Rz @ noisy.R_IS)
    info = {"scene_times": scene_t, "heading_error": err, "events": events, "positions_W": p3[:, 1]}
    return clean, noisy, info
