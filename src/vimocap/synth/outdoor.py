"""An outdoor scene for ``vimocap synth --body human --scene outdoor``: paving and grass, a tree line
whose foliage sways, the sky, sunlight that changes as clouds pass, and hard shadows.

Per camera (:func:`make_outdoor_view`): pixel rays are intersected with the ground ``z = 0``
(paving of 0.5 m stones with joints up to 60 % of the tree line's radius, grass beyond) and a
tree line, a vertical cylinder of radius ``radius`` around the capture centre whose height
varies between 2.5 and 4.5 m along it; above is the sky (a vertical gradient with faint clouds).
The foliage's texture (value noise and leaf blobs, in the cylinder's arc-length and height
coordinates) is re-sampled every frame with a horizontal sway that grows with the height and
varies along the tree line and over time (gusts), so no background frame repeats.

Sun (:func:`sun_direction`): azimuth uniform, elevation 35-65 degrees, from ``rng``. Clouds
(:func:`cloud_cover`): a smooth random cover in [0, 1] over time (time scale ``cloud_period``);
the direct sunlight is ``1 - cloud_dim * cover``: it scales the frame's gain and the hard
shadows' strength ``shadow_strength * (1 - cover)``. Hard shadows: the bodies' skinned meshes
are projected onto the ground along the sun and rasterised in the camera (done by
:class:`vimocap.synth.human.HumanFrameRenderer`); ground pixels inside are darkened.

Convention: ``W`` Z-up, metres, seconds; images (H, W, 3) float32 in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vimocap._validate import as_rng
from vimocap.synth.scene import Background, _pixel_rays, _remap_flat, _value_noise
from vimocap.vision.camera import Camera

__all__ = ["OutdoorConfig", "OutdoorView", "make_outdoor_view", "sun_direction", "cloud_cover"]

_TEX = 0.04  # foliage texture, metres per texel


@dataclass(frozen=True)
class OutdoorConfig:
    """Options of the outdoor scene.

    sway_m: foliage sway amplitude at 6 m height (proportional to the height), metres (default 0.12). sway_hz: its frequency
    (default 0.4). cloud_period: time scale of the cloud cover, s (default 6). cloud_dim: share
    of the light a full cloud takes (default 0.45). shadow_strength: darkening of the ground in
    the full sun's hard shadow (default 0.55). passer_by: a second person walks past in the
    background (not in the masks; default True), on a straight line across one camera's view,
    ``passer_distance`` metres (default 1.5) farther from the subject than that camera, so that
    camera sees it pass behind the subject.
    """

    sway_m: float = 0.12
    sway_hz: float = 0.4
    cloud_period: float = 6.0
    cloud_dim: float = 0.45
    shadow_strength: float = 0.55
    passer_by: bool = True
    passer_distance: float = 1.5

    def __post_init__(self) -> None:
        for f, lo, hi in (("sway_m", 0.0, 2.0), ("sway_hz", 0.0, 5.0), ("cloud_period", 0.5, 600.0),
                          ("cloud_dim", 0.0, 1.0), ("shadow_strength", 0.0, 1.0), ("passer_distance", 0.0, 20.0)):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"OutdoorConfig.{f}: expected a number in [{lo}, {hi}], got {v!r}")
        if not isinstance(self.passer_by, bool):
            raise ValueError(f"OutdoorConfig.passer_by: expected True or False, got {self.passer_by!r}")


def sun_direction(rng=None) -> np.ndarray:
    """(3,) unit direction towards the sun in ``W``: azimuth uniform, elevation 35-65 degrees."""
    gen = as_rng(rng)
    az = gen.uniform(-math.pi, math.pi)
    el = math.radians(gen.uniform(35.0, 65.0))
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def cloud_cover(times, config: OutdoorConfig, rng=None) -> np.ndarray:
    """Cloud cover (N,) in [0, 1] at scene times (N,) s: a sum of random slow sinusoids, squashed."""
    gen = as_rng(rng)
    t = np.asarray(times, dtype=np.float64)
    f = gen.uniform(0.5, 1.5, 4) / config.cloud_period
    p = gen.uniform(0, 2 * math.pi, 4)
    a = gen.uniform(0.5, 1.0, 4)
    bias = gen.uniform(-0.8, 0.4)
    x = bias + sum(a[i] * np.sin(2 * math.pi * f[i] * t + p[i]) for i in range(4)) / 2.0
    return np.clip(0.5 + 0.5 * np.tanh(2.0 * x), 0.0, 1.0)


@dataclass(frozen=True, eq=False)
class OutdoorView:
    """One camera's outdoor background: ``static`` (H, W, 3) float32 (ground and sky, lit),
    ``floor_xy`` (H, W, 2) world (x, y) of the ground seen (NaN elsewhere), the foliage pixels
    (``fol_idx`` (F,) flat indices, ``fol_s``, ``fol_z``, ``fol_phase``, ``fol_vignette`` (F,)) and its texture
    ``fol_tex`` (Hs, Ws, 3); ``config``."""

    static: np.ndarray
    floor_xy: np.ndarray
    fol_idx: np.ndarray
    fol_s: np.ndarray
    fol_z: np.ndarray
    fol_phase: np.ndarray
    fol_vignette: np.ndarray
    fol_tex: np.ndarray
    config: OutdoorConfig

    @property
    def background(self) -> Background:
        """The view at rest as a :class:`~vimocap.synth.scene.Background` (floor for shadows)."""
        return Background(self.static, self.floor_xy)

    def frame(self, t: float) -> np.ndarray:
        """The background image (H, W, 3) float32 at scene time ``t``: the foliage swayed."""
        img = self.static.copy()
        if self.fol_idx.size:
            c = self.config
            gust = 0.6 + 0.4 * math.sin(2 * math.pi * 0.07 * t)
            ds = c.sway_m * gust * (self.fol_z / 6.0) * np.sin(2 * math.pi * c.sway_hz * t + self.fol_phase)
            cols = _remap_flat(self.fol_tex, (self.fol_s + ds) / _TEX, self.fol_z / _TEX, cv2.BORDER_WRAP)
            img.reshape(-1, 3)[self.fol_idx] = np.clip(cols * self.fol_vignette[:, None], 0.0, 1.0)
        return img


def _foliage_texture(gen, length: float, height: float) -> np.ndarray:
    Ws, Hs = int(math.ceil(length / _TEX)) + 2, int(math.ceil(height / _TEX)) + 2
    uu, vv = np.meshgrid(np.arange(Ws, dtype=np.float32) * _TEX, np.arange(Hs, dtype=np.float32) * _TEX)
    n = _value_noise(gen, uu, vv, (0.08, 0.3, 1.2))
    base = np.array([0.16, 0.30, 0.10], dtype=np.float32) * gen.uniform(0.8, 1.2)
    tex = base * (1.0 + 0.6 * n)[..., None]
    tex = np.ascontiguousarray(tex, dtype=np.float32)
    for _ in range(int(length * height * 3)):  # leaf clusters, lighter and darker
        c = (int(gen.uniform(0, Ws)), int(gen.uniform(0, Hs)))
        ax = (int(gen.uniform(2, 9)), int(gen.uniform(2, 6)))
        col = tuple(float(x) for x in base * gen.uniform(0.5, 1.8) * np.array([1.0, gen.uniform(0.9, 1.2), 1.0]))
        cv2.ellipse(tex, c, ax, float(gen.uniform(0, 180)), 0, 360, col, thickness=-1)
    # a few trunks near the ground
    for _ in range(int(length / 3)):
        x = int(gen.uniform(0, Ws))
        w = int(gen.uniform(3, 8))
        cv2.rectangle(tex, (x, 0), (x + w, int(gen.uniform(1.0, 2.5) / _TEX)), (0.2, 0.14, 0.09), thickness=-1)
    return np.clip(tex, 0.0, 1.0)


def make_outdoor_view(cam: Camera, config: OutdoorConfig, radius: float, centre_W, sun_W, ambient: float,
                      rng=None) -> OutdoorView:
    """The outdoor background of ``cam`` (see the module docstring); the same ``rng`` seed gives
    every camera the same place (textures are functions of world coordinates)."""
    gen = as_rng(rng)
    centre = np.asarray(centre_W, dtype=np.float64)
    sun = np.asarray(sun_W, dtype=np.float64)
    H, W = cam.height, cam.width
    d = _pixel_rays(cam).reshape(-1, 3)
    e = cam.center_W
    # tree line height along the cylinder: 2.5..4.5 m, varying with the angle
    n_ang = 720
    prof = 3.5 + 1.0 * _value_noise(gen, np.arange(n_ang) * 0.1, np.zeros(n_ang), (0.6, 2.0)) * 1.6
    prof = np.clip(prof, 2.5, 4.5)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < -1e-9, -e[2] / d[:, 2], np.inf)
        # ray-cylinder (horizontal part), from inside: the far root
        ox, oy = e[0] - centre[0], e[1] - centre[1]
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (ox * d[:, 0] + oy * d[:, 1])
        cc = ox * ox + oy * oy - radius * radius
        t_cyl = (-b + np.sqrt(np.maximum(b * b - 4 * a * cc, 0.0))) / (2 * a)
    P_cyl = e + t_cyl[:, None] * d
    ang = np.arctan2(P_cyl[:, 1] - centre[1], P_cyl[:, 0] - centre[0])
    top = prof[((ang + math.pi) / (2 * math.pi) * n_ang).astype(np.int64) % n_ang]
    hit_cyl = np.isfinite(t_cyl) & (P_cyl[:, 2] >= 0) & (P_cyl[:, 2] <= top) & (t_cyl < t_ground)
    ground = np.isfinite(t_ground) & ~hit_cyl
    sky = ~hit_cyl & ~ground
    img: np.ndarray = np.zeros((H * W, 3), dtype=np.float32)
    lit = np.float32(ambient + (1.0 - ambient) * max(sun[2], 0.0))

    # ground: paving near the centre, grass beyond
    Pg = e + t_ground[ground, None] * d[ground]
    X, Y = Pg[:, 0] - centre[0], Pg[:, 1] - centre[1]
    r = np.hypot(X, Y)
    stone = 0.5
    table = gen.uniform(-1, 1, (64, 64)).astype(np.float32)
    tint = table[np.floor(X / stone).astype(np.int64) % 64, np.floor(Y / stone).astype(np.int64) % 64]
    fx, fy = np.mod(X / stone, 1.0), np.mod(Y / stone, 1.0)
    joint = (np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) < 0.012 / stone).astype(np.float32)
    grain = _value_noise(gen, X, Y, (0.02, 0.1, 0.5))
    pave_col = np.array(gen.uniform(0.45, 0.62, 3), dtype=np.float32) * np.array([1.0, 0.97, 0.9], np.float32)
    pave = pave_col * (1 + 0.1 * tint)[:, None] * (1 + 0.2 * grain)[:, None] * (1 - 0.45 * joint)[:, None]
    gnoise = _value_noise(gen, X, Y, (0.03, 0.15, 0.8))
    grass = np.array([0.22, 0.38, 0.12], np.float32) * (1 + 0.45 * gnoise)[:, None]
    w = np.clip((r - 0.6 * radius) / 0.6, 0.0, 1.0)[:, None].astype(np.float32)
    img[ground] = ((1 - w) * pave + w * grass) * lit

    # sky: gradient and faint clouds
    el = np.arcsin(np.clip(d[sky, 2], -1, 1))
    g = np.clip(el / (0.5 * math.pi), 0, 1)[:, None].astype(np.float32)
    horizon = np.array([0.82, 0.86, 0.9], np.float32)
    zenith = np.array([0.35, 0.55, 0.85], np.float32)
    cl = np.clip(_value_noise(gen, d[sky, 0] / np.maximum(d[sky, 2], 0.05), d[sky, 1] / np.maximum(d[sky, 2], 0.05),
                              (0.3, 1.0)), 0, 1)[:, None]
    img[sky] = (1 - g) * horizon + g * zenith + 0.25 * cl * (1 - g)

    # foliage: coordinates on the cylinder (arc length, height); a phase per place
    fol_idx = np.flatnonzero(hit_cyl)
    s = ((ang[hit_cyl] + math.pi) * radius).astype(np.float32)
    z = P_cyl[hit_cyl, 2].astype(np.float32)
    length = 2 * math.pi * radius
    tex = _foliage_texture(gen, length, 6.2) * lit
    phase = (2 * math.pi * (0.5 + 0.5 * _value_noise(gen, s, np.zeros_like(s), (2.0, 6.0)))).astype(np.float32)
    img[fol_idx] = _remap_flat(np.ascontiguousarray(tex), s / _TEX, z / _TEX, cv2.BORDER_WRAP)
    img = img.reshape(H, W, 3)
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    r2 = ((uu - cam.cx) / (0.5 * W)) ** 2 + ((vv - cam.cy) / (0.5 * W)) ** 2
    img *= (1.0 - 0.18 * r2)[..., None]
    np.clip(img, 0.0, 1.0, out=img)
    floor_xy = np.full((H * W, 2), np.nan, dtype=np.float32)
    Pgx = np.full(H * W, np.nan)
    Pgy = np.full(H * W, np.nan)
    Pgx[ground], Pgy[ground] = Pg[:, 0], Pg[:, 1]
    floor_xy[:, 0], floor_xy[:, 1] = Pgx, Pgy
    vig = (1.0 - 0.18 * r2).reshape(-1)[fol_idx].astype(np.float32)
    return OutdoorView(np.ascontiguousarray(img, dtype=np.float32), floor_xy.reshape(H, W, 2), fol_idx, s, z,
                       phase, vig, np.ascontiguousarray(tex, dtype=np.float32), config)
