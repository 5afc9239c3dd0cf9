"""Synthetic camera images: a shaded capsule body in a cluttered, textured room under changing light.

Per camera, a static background is made once (:func:`make_background`): the camera's pixel rays
are intersected with a room box (floor ``z = 0``, four walls beyond the cameras, a ceiling), so
the floor and the walls are the same 3D surfaces in every camera. The floor carries tiles of
random tint with grout lines and grain and gets darker away from the capture centre (the ground
plane gradient); the walls carry value noise, many random rectangles (posters, furniture,
doors) and blobs; an optical blur and a vignette finish it.

Per frame (:class:`FrameRenderer`, one numba kernel over the image): the body's capsules are
drawn with a z-buffer as the same tapered stadiums :func:`vimocap.vision.render.render_silhouettes`
uses (so the ground-truth mask is exactly that silhouette), shaded with Lambert lighting from a
lamp above (per-segment clothing colours); the floor darkens in soft shadow blobs under the
feet and the pelvis; the whole image is multiplied by a global gain that drifts over time (the
scene's light and each camera's auto exposure), a per-camera white balance and a linear
brightness gradient whose direction and strength move over time; then sensor noise is added.
So background subtraction against any one frame, or the median frame, is imperfect.

Masks: 8-bit, 0 = background, 255 = body, one per frame (written as PNG files by the session
generator, like ``pose2sim_demo/masks``).

Convention: pixel ``(v, u)`` has its centre at OpenCV coordinates ``(u, v)``; frames are RGB
``(H, W, 3)`` uint8; metres, seconds, radians; ``W`` Z-up.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from vimocap._validate import as_rng, check_int
from vimocap.body import BodyModel, forward_kinematics
from vimocap.vision.camera import Camera
from vimocap.vision.render import project_capsules

logger = logging.getLogger(__name__)

__all__ = ["SceneConfig", "Background", "Appearance", "Lighting", "FrameRenderer", "make_background",
           "make_appearance", "make_lighting", "scene_light", "shadow_blobs"]

_NOISE_PAD = 32


@dataclass(frozen=True)
class SceneConfig:
    """Options of the synthetic images.

    room_margin: the walls stand this far beyond the farthest camera, metres. room_height: m.
    tile: floor tile size, metres. clutter: rectangles per wall (blobs: half as many).
    light_W: direction towards the lamp in ``W`` (normalised). ambient: ambient share of shading.
    gain_drift: amplitude of the global gain drift (fraction). gradient: amplitude of the moving
    brightness gradient across the image (fraction). noise_sigma: sensor noise, 8-bit levels.
    shadow_strength: darkening at the centre of a foot shadow (fraction).
    """

    room_margin: float = 3.0
    room_height: float = 3.5
    tile: float = 0.6
    clutter: int = 40
    light_W: tuple[float, float, float] = (0.35, -0.25, 1.0)
    ambient: float = 0.4
    gain_drift: float = 0.12
    gradient: float = 0.2
    noise_sigma: float = 2.0
    shadow_strength: float = 0.5

    def __post_init__(self) -> None:
        for f in ("room_margin", "room_height", "tile"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SceneConfig.{f}: expected a positive length in metres, got {v!r}")
        for f in ("ambient", "gain_drift", "gradient", "shadow_strength"):
            v = getattr(self, f)
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise ValueError(f"SceneConfig.{f}: expected a fraction in [0, 1], got {v!r}")
        if not (math.isfinite(self.noise_sigma) and 0 <= self.noise_sigma <= 40):
            raise ValueError(f"SceneConfig.noise_sigma: expected 0..40 grey levels, got {self.noise_sigma!r}")
        check_int(self.clutter, "SceneConfig.clutter", 0)


# ============================================================================ background
@dataclass(frozen=True)
class Background:
    """A camera's static background: ``image`` (H, W, 3) float32 reflectance-times-light in
    [0, 1]; ``floor_xy`` (H, W, 2) float32 world (x, y) of the floor seen at each pixel (NaN where
    the pixel sees a wall or the ceiling)."""

    image: np.ndarray
    floor_xy: np.ndarray


def _remap_flat(src: np.ndarray, mx: np.ndarray, my: np.ndarray, border: int) -> np.ndarray:
    """cv2.remap at any number of points (1-D coordinate arrays); returns (n,) or (n, C)."""
    n = mx.size
    cols = 1024
    rows = max(1, -(-n // cols))
    pad = rows * cols - n
    fx = np.concatenate([mx.ravel(), np.zeros(pad)]).astype(np.float32).reshape(rows, cols)
    fy = np.concatenate([my.ravel(), np.zeros(pad)]).astype(np.float32).reshape(rows, cols)
    out = cv2.remap(src, fx, fy, cv2.INTER_LINEAR, borderMode=border)
    return out.reshape((rows * cols,) + src.shape[2:])[:n]


def _value_noise(gen: np.random.Generator, u: np.ndarray, v: np.ndarray, scales: tuple[float, ...],
                 size: int = 128) -> np.ndarray:
    """Multi-octave value noise (mean 0, about unit range) at surface coordinates u, v (metres)."""
    shape = np.shape(u)
    out = np.zeros(int(np.prod(shape)), dtype=np.float32)
    amp_total = 0.0
    for i, s in enumerate(scales):
        grid = gen.random((size, size), dtype=np.float32) * 2.0 - 1.0
        mx = np.mod(np.ravel(u) / s, size)
        my = np.mod(np.ravel(v) / s, size)
        amp = 0.6 ** i
        out += amp * _remap_flat(grid, mx, my, cv2.BORDER_WRAP)
        amp_total += amp
    return (out / amp_total).reshape(shape)


def _pixel_rays(cam: Camera, step: int = 4) -> np.ndarray:
    """Unit ray directions (H, W, 3) in ``W`` of every pixel centre: undistorted on a grid of
    every ``step``-th pixel and interpolated bilinearly (distortion is smooth)."""
    H, W = cam.height, cam.width
    gu = np.arange(0, W + step, step, dtype=np.float64)
    gv = np.arange(0, H + step, step, dtype=np.float64)
    uu, vv = np.meshgrid(gu, gv)
    d = cam.rays_W(np.stack([uu, vv], axis=-1).reshape(-1, 2)).reshape(len(gv), len(gu), 3).astype(np.float32)
    mx, my = np.meshgrid(np.arange(W, dtype=np.float32) / step, np.arange(H, dtype=np.float32) / step)
    full = cv2.remap(d, mx, my, cv2.INTER_LINEAR)
    full = full.astype(np.float64)
    return full / np.linalg.norm(full, axis=-1, keepdims=True)


def _room_hits(cam: Camera, half: float, height: float, centre: np.ndarray):
    d = _pixel_rays(cam).reshape(-1, 3)
    H, W = cam.height, cam.width
    e = cam.center_W
    big = 1e9
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 2] < -1e-9, -e[2] / d[:, 2], big)
        t_ceil = np.where(d[:, 2] > 1e-9, (height - e[2]) / d[:, 2], big)
        tx = np.where(np.abs(d[:, 0]) > 1e-9, (centre[0] + np.sign(d[:, 0]) * half - e[0]) / d[:, 0], big)
        ty = np.where(np.abs(d[:, 1]) > 1e-9, (centre[1] + np.sign(d[:, 1]) * half - e[1]) / d[:, 1], big)
    ts = np.stack([t_floor, t_ceil, tx, ty], axis=1)
    which = np.argmin(ts, axis=1)
    t = ts[np.arange(len(ts)), which]
    P = e + t[:, None] * d
    # walls: 2 = x wall (+x if the ray goes that way), 3 = y wall
    wall = np.where(which == 2, np.where(d[:, 0] > 0, 0, 1), np.where(d[:, 1] > 0, 2, 3))
    return which.reshape(H, W), wall.reshape(H, W), P.reshape(H, W, 3), t.reshape(H, W)


_TEX = 0.02  # wall texture resolution, metres per texel


def _wall_texture(gen: np.random.Generator, length: float, height: float, clutter: int) -> np.ndarray:
    """One wall's texture (Hs, Ws, 3) float32: base colour, value noise, rectangles, ellipses."""
    Ws, Hs = int(math.ceil(length / _TEX)) + 2, int(math.ceil(height / _TEX)) + 2
    base = gen.uniform(0.45, 0.85, 3).astype(np.float32)
    uu, vv = np.meshgrid(np.arange(Ws, dtype=np.float32) * _TEX, np.arange(Hs, dtype=np.float32) * _TEX)
    tex = base * (1.0 + 0.18 * _value_noise(gen, uu, vv, (0.05, 0.25, 1.0)))[..., None]
    tex = np.ascontiguousarray(tex, dtype=np.float32)
    for _ in range(clutter):
        c = (float(gen.uniform(0, length)), float(gen.uniform(0, height - 0.2)))
        w, h = float(gen.uniform(0.2, 2.0)), float(gen.uniform(0.2, 1.6))
        col = tuple(float(x) for x in gen.uniform(0.05, 0.95, 3))
        p0 = (int((c[0] - w / 2) / _TEX), int((c[1] - h / 2) / _TEX))
        p1 = (int((c[0] + w / 2) / _TEX), int((c[1] + h / 2) / _TEX))
        cv2.rectangle(tex, p0, p1, col, thickness=-1)
        if gen.random() < 0.5:  # a frame around it
            cv2.rectangle(tex, p0, p1, tuple(0.5 * x for x in col), thickness=2)
    for _ in range(clutter // 2):
        c = (int(gen.uniform(0, length) / _TEX), int(gen.uniform(0, height) / _TEX))
        ax = (int(gen.uniform(0.1, 0.8) / _TEX), int(gen.uniform(0.1, 0.8) / _TEX))
        col = tuple(float(x) for x in gen.uniform(0.05, 0.95, 3))
        cv2.ellipse(tex, c, ax, float(gen.uniform(0, 180)), 0, 360, col, thickness=-1)
    tex[: int(0.12 / _TEX)] *= 0.35  # skirting board (row 0 is z = 0)
    return tex


def make_background(cam: Camera, config: SceneConfig, room_half: float, centre_W, rng=None) -> Background:
    """The static background of ``cam`` in a square room of half-size ``room_half`` (metres)
    around ``centre_W`` (see the module docstring). Wall and floor textures are functions of
    the world coordinates, so with the same ``rng`` seed every camera sees the same room."""
    gen = as_rng(rng)
    centre = np.asarray(centre_W, dtype=np.float64)
    which, wall_id, P, dist = _room_hits(cam, room_half, config.room_height, centre)
    H, W = which.shape
    X, Y, Z = P[..., 0], P[..., 1], P[..., 2]
    img = np.zeros((H, W, 3), dtype=np.float32)

    # --- floor: tinted tiles, grout, grain, darker away from the centre
    tile = config.tile
    table = gen.uniform(-1.0, 1.0, (64, 64, 3)).astype(np.float32)
    base_floor = np.array(gen.uniform(0.35, 0.6, 3), dtype=np.float32)
    on = which == 0
    Xf, Yf = X[on] - centre[0], Y[on] - centre[1]
    tint = table[np.floor(Xf / tile).astype(np.int64) % 64, np.floor(Yf / tile).astype(np.int64) % 64]
    fx, fy = np.mod(Xf / tile, 1.0), np.mod(Yf / tile, 1.0)
    grout = (np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) < 0.02 / tile).astype(np.float32)
    grain = _value_noise(gen, Xf, Yf, (0.02, 0.08, 0.3))
    fall = (1.0 - 0.45 * np.clip(np.hypot(Xf, Yf) / (room_half * 1.2), 0, 1)).astype(np.float32)
    img[on] = (base_floor * (1.0 + 0.12 * tint) * (1.0 + 0.25 * grain[:, None]) * (1.0 - 0.5 * grout[:, None])
               * fall[:, None])

    # --- walls: textures in wall coordinates (s along the wall from its left end, z up)
    length = 2.0 * room_half
    for w in range(4):
        tex = _wall_texture(gen, length, config.room_height, config.clutter)
        on = (which >= 2) & (wall_id == w)
        if not np.any(on):
            continue
        s = (Y[on] - centre[1] if w < 2 else X[on] - centre[0]) + room_half
        img[on] = _remap_flat(tex, s / _TEX, Z[on] / _TEX, cv2.BORDER_REFLECT)
    on = which == 1
    img[on] = 0.8 * (1.0 + 0.05 * _value_noise(gen, X[on], Y[on], (0.5,)))[:, None]

    # light falloff with distance for walls and ceiling; vignette; optical blur
    far = which != 0
    img[far] *= (1.0 - 0.35 * np.clip((dist[far] - 4.0) / 15.0, 0, 1))[:, None].astype(np.float32)
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    r2 = ((uu - cam.cx) / (0.5 * W)) ** 2 + ((vv - cam.cy) / (0.5 * W)) ** 2
    img *= (1.0 - 0.22 * r2)[..., None]
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    np.clip(img, 0.0, 1.0, out=img)
    floor_xy = np.full((H, W, 2), np.nan, dtype=np.float32)
    floor_xy[which == 0, 0] = X[which == 0]
    floor_xy[which == 0, 1] = Y[which == 0]
    return Background(np.ascontiguousarray(img, dtype=np.float32), floor_xy)


# ============================================================================ appearance, lighting
_PARTS = {"pelvis": "pants", "thigh": "pants", "shank": "pants", "foot": "shoes", "chest": "shirt",
          "upper_arm": "shirt", "forearm": "sleeve", "head": "skin"}


@dataclass(frozen=True)
class Appearance:
    """Albedo (K, 3) in [0, 1] of each capsule of the model (capsule order of ``capsule_arrays``)."""

    albedo: np.ndarray


def make_appearance(model: BodyModel, rng=None) -> Appearance:
    """Clothing colours per body part (shirt, sleeves, pants, shoes, skin), drawn from ``rng``."""
    gen = as_rng(rng)
    palette = {
        "shirt": gen.uniform(0.15, 0.9, 3),
        "pants": gen.uniform(0.05, 0.5, 3),
        "shoes": gen.uniform(0.02, 0.25, 3),
        "skin": np.array([0.85, 0.65, 0.52]) * gen.uniform(0.55, 1.0),
    }
    palette["sleeve"] = palette["shirt"] * 0.85
    seg, _, _, _ = model.capsule_arrays()
    alb = np.empty((len(seg), 3))
    for i, k in enumerate(seg):
        name = model.segment_names[k]
        part = next((p for key, p in _PARTS.items() if key in name), "shirt")
        alb[i] = palette[part]
    return Appearance(np.clip(alb, 0, 1))


@dataclass(frozen=True)
class Lighting:
    """Per-frame lighting of one camera: ``gain`` (N, 3) (global drift x exposure x white
    balance) and ``gradient`` (N, 2) (brightness slope per half image width along u and v)."""

    gain: np.ndarray
    gradient: np.ndarray


def make_lighting(scene_times: np.ndarray, scene_gain: np.ndarray | None, config: SceneConfig, rng=None) -> Lighting:
    """Lighting at a camera's frame times (scene seconds). ``scene_gain``: the shared scene light
    drift (N,) at those times (from :func:`scene_light`), or None; the camera adds its own
    exposure drift, white balance and a rotating brightness gradient."""
    gen = as_rng(rng)
    t = np.asarray(scene_times, dtype=np.float64)
    wb = gen.uniform(0.9, 1.1, 3)
    f1, f2 = gen.uniform(0.03, 0.1), gen.uniform(0.15, 0.4)
    p1, p2 = gen.uniform(0, 2 * math.pi, 2)
    expo = 1.0 + 0.5 * config.gain_drift * (np.sin(2 * math.pi * f1 * t + p1) + 0.5 * np.sin(2 * math.pi * f2 * t + p2))
    shared = np.ones_like(t) if scene_gain is None else np.asarray(scene_gain, dtype=np.float64)
    gain = (shared * expo)[:, None] * wb[None, :]
    w0, a0 = gen.uniform(0.05, 0.2) * (1 if gen.random() < 0.5 else -1), gen.uniform(0, 2 * math.pi)
    amp = config.gradient * (0.6 + 0.4 * np.sin(2 * math.pi * gen.uniform(0.05, 0.15) * t + gen.uniform(0, 6.3)))
    ang = a0 + 2 * math.pi * w0 * t
    grad = np.stack([amp * np.cos(ang), amp * np.sin(ang)], axis=1)
    return Lighting(gain, grad)


def scene_light(scene_times: np.ndarray, config: SceneConfig, rng=None) -> np.ndarray:
    """The shared light level (N,) of the scene at scene times: slow drift around 1."""
    gen = as_rng(rng)
    t = np.asarray(scene_times, dtype=np.float64)
    f = gen.uniform(0.02, 0.12, 3)
    p = gen.uniform(0, 2 * math.pi, 3)
    a = config.gain_drift * np.array([0.6, 0.3, 0.1])
    return 1.0 + sum(a[i] * np.sin(2 * math.pi * f[i] * t + p[i]) for i in range(3))


def shadow_blobs(model: BodyModel, poses: np.ndarray, strength: float) -> np.ndarray:
    """Soft floor shadows (N, 3, 4) per frame: (x, y, sigma, strength) under each foot and the pelvis."""
    from vimocap.body import joint_positions

    names = model.joint_position_names
    jp = joint_positions(model, poses)
    out = np.zeros((len(poses), 3, 4))
    for i, side in enumerate(("r", "l")):
        try:
            c = 0.5 * (jp[:, names.index(f"{side}_heel")] + jp[:, names.index(f"{side}_toe")])
        except ValueError:
            c = jp[:, names.index(f"{side}_ankle")]
        h = np.maximum(c[:, 2], 0.0)
        out[:, i, :2] = c[:, :2]
        out[:, i, 2] = 0.1 + 0.4 * h
        out[:, i, 3] = strength * np.exp(-h / 0.25)
    pel = jp[:, 0]
    out[:, 2, :2] = pel[:, :2]
    out[:, 2, 2] = 0.28
    out[:, 2, 3] = 0.45 * strength
    return out


# ============================================================================ the frame kernel
@njit(cache=True, nogil=True)
def _draw_body(ends, radius, valid, zends, r3d, light_C, ambient, zbuf, shade, cid, box):  # pragma: no cover - numba
    """z-buffered tapered stadiums with Lambert shading; the inside test is exactly that of
    :func:`vimocap.vision.render.render_silhouettes` (no fastmath here)."""
    H, W = zbuf.shape
    # clear what the previous frame drew (box[0..3] = u0, u1, v0, v1 of its body pixels)
    for v in range(box[2], box[3] + 1):
        for u in range(box[0], box[1] + 1):
            zbuf[v, u] = np.inf
            cid[v, u] = -1
    box[0] = W
    box[1] = -1
    box[2] = H
    box[3] = -1
    K = valid.shape[0]
    for k in range(K):
        if not valid[k]:
            continue
        ax = ends[k, 0, 0]
        ay = ends[k, 0, 1]
        bx = ends[k, 1, 0]
        by = ends[k, 1, 1]
        ra = radius[k, 0]
        rb = radius[k, 1]
        rmax = ra if ra > rb else rb
        u0 = max(int(np.floor(min(ax, bx) - rmax)), 0)
        u1 = min(int(np.ceil(max(ax, bx) + rmax)), W - 1)
        v0 = max(int(np.floor(min(ay, by) - rmax)), 0)
        v1 = min(int(np.ceil(max(ay, by) + rmax)), H - 1)
        dx = bx - ax
        dy = by - ay
        L2 = dx * dx + dy * dy
        inv = 1.0 / L2 if L2 > 1e-12 else 0.0
        dr = rb - ra
        za = zends[k, 0]
        dz = zends[k, 1] - za
        if u0 <= u1 and v0 <= v1:
            box[0] = min(box[0], u0)
            box[1] = max(box[1], u1)
            box[2] = min(box[2], v0)
            box[3] = max(box[3], v1)
        for v in range(v0, v1 + 1):
            for u in range(u0, u1 + 1):
                qx = u - ax
                qy = v - ay
                t = (qx * dx + qy * dy) * inv
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                ex = qx - t * dx
                ey = qy - t * dy
                rr = ra + t * dr
                d2 = ex * ex + ey * ey
                if d2 <= rr * rr:
                    dn = math.sqrt(d2)
                    e = dn / rr if rr > 0 else 0.0
                    nz = math.sqrt(max(1.0 - e * e, 0.0))
                    depth = za + t * dz - r3d[k] * nz
                    if depth < zbuf[v, u]:
                        zbuf[v, u] = depth
                        cid[v, u] = k
                        nx = e * ex / dn if dn > 0 else 0.0
                        ny = e * ey / dn if dn > 0 else 0.0
                        lam = nx * light_C[0] + ny * light_C[1] - nz * light_C[2]
                        if lam < 0.0:
                            lam = 0.0
                        shade[v, u] = ambient + (1.0 - ambient) * lam


@njit(cache=True, nogil=True)
def _compose(bg, is_floor, floor_xy, albedo, cid, shade, box, blobs, boxes, gain, grad, cx, cy, halfw, noise, dv,
             du, out, mask):  # pragma: no cover - numba
    """Background (with floor shadows) or body colour, times the lighting, plus noise -> uint8.

    No fastmath: with it, LLVM may compute a pixel with FMA in the vector loop and without in the
    scalar remainder, and which pixels fall where depends on the arrays' alignment, so the same
    seed could give frames differing by one grey level."""
    H, W = mask.shape
    nb = blobs.shape[0]
    b0 = box[0]
    b1 = box[1]
    b2 = box[2]
    b3 = box[3]
    # shadows only inside the union of their boxes
    s0 = W
    s1 = -1
    s2 = H
    s3 = -1
    for b in range(nb):
        if boxes[b, 0] <= boxes[b, 1] and boxes[b, 2] <= boxes[b, 3]:
            s0 = min(s0, boxes[b, 0])
            s1 = max(s1, boxes[b, 1])
            s2 = min(s2, boxes[b, 2])
            s3 = max(s3, boxes[b, 3])
    g0 = np.float32(gain[0] * 255.0)
    g1 = np.float32(gain[1] * 255.0)
    g2 = np.float32(gain[2] * 255.0)
    lu = np.empty(W, dtype=np.float32)
    for u in range(W):
        lu[u] = np.float32(grad[0] * (u - cx) / halfw)
    zero = np.float32(0.0)
    top = np.float32(255.0)
    half = np.float32(0.5)
    for v in range(H):
        lv = np.float32(1.0 + grad[1] * (v - cy) / halfw)
        body_row = b2 <= v and v <= b3
        shadow_row = s2 <= v and v <= s3
        for u in range(W):
            L = lv + lu[u]
            k = -1
            if body_row and b0 <= u and u <= b1:
                k = cid[v, u]
            if k >= 0:
                mask[v, u] = 255
                s = np.float32(shade[v, u])
                c0 = np.float32(albedo[k, 0]) * s
                c1 = np.float32(albedo[k, 1]) * s
                c2 = np.float32(albedo[k, 2]) * s
            else:
                mask[v, u] = 0
                c0 = bg[v, u, 0]
                c1 = bg[v, u, 1]
                c2 = bg[v, u, 2]
                if shadow_row and s0 <= u and u <= s1 and is_floor[v, u]:
                    f = np.float32(1.0)
                    for b in range(nb):
                        if boxes[b, 0] <= u and u <= boxes[b, 1] and boxes[b, 2] <= v and v <= boxes[b, 3]:
                            ddx = floor_xy[v, u, 0] - blobs[b, 0]
                            ddy = floor_xy[v, u, 1] - blobs[b, 1]
                            sg = blobs[b, 2]
                            f *= np.float32(1.0 - blobs[b, 3] * math.exp(-(ddx * ddx + ddy * ddy) / (2.0 * sg * sg)))
                    c0 *= f
                    c1 *= f
                    c2 *= f
            val0 = c0 * L * g0 + np.float32(noise[v + dv, u + du, 0]) + half
            val1 = c1 * L * g1 + np.float32(noise[v + dv, u + du, 1]) + half
            val2 = c2 * L * g2 + np.float32(noise[v + dv, u + du, 2]) + half
            out[v, u, 0] = np.uint8(min(max(val0, zero), top))
            out[v, u, 1] = np.uint8(min(max(val1, zero), top))
            out[v, u, 2] = np.uint8(min(max(val2, zero), top))


def _blob_boxes(cam: Camera, blobs: np.ndarray) -> np.ndarray:
    """Pixel boxes (N, B, 4) int64 (u0, u1, v0, v1) of the 3-sigma discs of floor blobs (N, B, 4)."""
    N, B = blobs.shape[:2]
    ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (16, 2)
    pts = np.zeros((N, B, 16, 3))
    pts[..., :2] = blobs[:, :, None, :2] + 3.0 * blobs[:, :, None, 2:3] * ring
    uv, ok = cam.project_with_mask(pts)
    boxes = np.full((N, B, 4), -1, dtype=np.int64)  # empty box: u0 = -1 > u1 = -2
    boxes[..., 1] = -2
    good = ok.all(axis=-1)
    if np.any(good):
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            b = np.stack([np.floor(np.nanmin(u, -1)), np.ceil(np.nanmax(u, -1)), np.floor(np.nanmin(v, -1)),
                          np.ceil(np.nanmax(v, -1))], axis=-1)
        b = np.nan_to_num(b, nan=-1.0)
        b[..., 0:2] = np.clip(b[..., 0:2], -1, cam.width)
        b[..., 2:4] = np.clip(b[..., 2:4], -1, cam.height)
        boxes[good] = b[good].astype(np.int64)
    return boxes


class FrameRenderer:
    """Renders one camera's frames and masks (see the module docstring).

    model, camera: what to draw and through which camera; background, appearance: from
    :func:`make_background`, :func:`make_appearance`; config: :class:`SceneConfig`;
    rng: draws the sensor noise patterns and per-frame noise offsets (call order fixed).
    """

    def __init__(self, model: BodyModel, camera: Camera, background: Background, appearance: Appearance,
                 config: SceneConfig, rng=None) -> None:
        self.model = model
        self.camera = camera
        self.background = background
        self.appearance = appearance
        self.config = config
        self._gen = as_rng(rng)
        H, W = camera.height, camera.width
        if background.image.shape != (H, W, 3):
            raise ValueError(f"background: expected an image of shape {(H, W, 3)} for {camera.name}, "
                             f"got {background.image.shape}")
        self._noise = [np.clip(np.round(self._gen.standard_normal((H + _NOISE_PAD, W + _NOISE_PAD, 3))
                                        * config.noise_sigma), -127, 127).astype(np.int8) for _ in range(4)]
        light = np.asarray(config.light_W, dtype=np.float64)
        self._light_C = camera.R_CW @ (light / np.linalg.norm(light))
        self._is_floor = np.ascontiguousarray(np.isfinite(background.floor_xy[..., 0]))
        self._floor_xy = np.ascontiguousarray(np.nan_to_num(background.floor_xy, nan=0.0))
        self._zbuf = np.full((H, W), np.inf)
        self._shade = np.zeros((H, W), dtype=np.float32)
        self._cid = np.full((H, W), -1, dtype=np.int16)
        self._box = np.array([W, -1, H, -1], dtype=np.int64)  # body pixels of the last frame
        seg, p0, p1, r = model.capsule_arrays()
        self._caps = (seg, p0, p1, r)

    def render(self, poses: np.ndarray, lighting: Lighting):
        """Yield ``(frame (H, W, 3) uint8 RGB, mask (H, W) uint8 0/255)`` for poses (N, D),
        with ``lighting`` holding N rows."""
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        N = poses.shape[0]
        if lighting.gain.shape != (N, 3) or lighting.gradient.shape != (N, 2):
            raise ValueError(f"lighting: expected gain (N, 3) and gradient (N, 2) for N = {N} frames, "
                             f"got {lighting.gain.shape}, {lighting.gradient.shape}")
        cam = self.camera
        H, W = cam.height, cam.width
        seg, p0, p1, r = self._caps
        chunk = 64
        for start in range(0, N, chunk):
            x = poses[start:start + chunk]
            R, p = forward_kinematics(self.model, x)
            proj = project_capsules(self.model, [cam], fk=(R, p))
            Rk, pk = R[:, seg], p[:, seg]
            ends_W = np.stack([pk + np.einsum("nkij,kj->nki", Rk, p0), pk + np.einsum("nkij,kj->nki", Rk, p1)], axis=2)
            z = cam.world_to_camera(ends_W)[..., 2]
            blobs = shadow_blobs(self.model, x, self.config.shadow_strength)
            boxes = _blob_boxes(cam, blobs)
            for i in range(x.shape[0]):
                n = start + i
                frame = np.empty((H, W, 3), dtype=np.uint8)
                mask = np.empty((H, W), dtype=np.uint8)
                pat = self._noise[int(self._gen.integers(0, len(self._noise)))]
                dv, du = (int(v) for v in self._gen.integers(0, _NOISE_PAD, 2))
                _draw_body(np.ascontiguousarray(proj.ends[i, 0]), np.ascontiguousarray(proj.radius[i, 0]),
                           np.ascontiguousarray(proj.valid[i, 0]), np.ascontiguousarray(z[i]), r, self._light_C,
                           float(self.config.ambient), self._zbuf, self._shade, self._cid, self._box)
                _compose(self.background.image, self._is_floor, self._floor_xy, self.appearance.albedo, self._cid,
                         self._shade, self._box, np.ascontiguousarray(blobs[i]), np.ascontiguousarray(boxes[i]),
                         np.ascontiguousarray(lighting.gain[n]), np.ascontiguousarray(lighting.gradient[n]),
                         float(cam.cx), float(cam.cy), 0.5 * W, pat, dv, du, frame, mask)
                yield frame, mask
