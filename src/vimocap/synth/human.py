"""Synthetic camera images of a MakeHuman person (``vimocap synth --body human``).

The person (:func:`vimocap.body.mesh.load_human`) is posed by :class:`vimocap.synth.retarget.
HumanRetarget`, skinned (:func:`vimocap.body.mesh.skin_vertices`), projected through the camera
(distortion included) and rasterised with a z-buffer (:func:`vimocap.vision.raster.rasterize`,
back faces culled; the tights drawn 5 mm and the skirt 10 mm nearer the camera than they are, to
hide the skin poking through, and the body's triangles under a layer dropped). Shading is Lambert
with smooth vertex normals under the scene's lamp (:class:`vimocap.synth.scene.SceneConfig`),
interpolated per pixel; colours per material (:class:`HumanAppearance`): skin on the head, neck
and hands, hair on the top and back of the head, a shirt on the torso and upper arms, sleeves on
the forearms, trousers on the legs and the hips (below the ``spine04`` head), shoes on the feet,
dark eyes; with ``tights`` the stocking takes the shirt colour above the same waist line, the
trousers colour below it and the shoes colour on the feet; the ``skirt`` has its own colour. The
result is composited into the same room, floor shadows, lighting drift, white balance and
sensor noise as the capsule body (:mod:`vimocap.synth.scene`).

Motion blur (``blur_samples`` > 1): the frame is the mean of that many renders at times spread
evenly over the exposure (``shutter`` frame periods, centred on the frame time); the mask is the
pixels covered in at least half of them; the sensor noise is added once, after the mean.

Convention: frames RGB (H, W, 3) uint8, masks (H, W) uint8 0/255; ``W`` Z-up, metres, seconds.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from vimocap._validate import as_rng, check_int
from vimocap.body.mesh import MeshBody, skin_vertices, vertex_normals
from vimocap.synth.retarget import HumanRetarget
from vimocap.synth.scene import (
    _NOISE_PAD,
    Background,
    Lighting,
    SceneConfig,
    _blob_boxes,
    _compose,
    shadow_blobs,
)
from vimocap.vision.camera import Camera
from vimocap.vision.raster import project_vertices, rasterize

logger = logging.getLogger(__name__)

__all__ = ["MATERIALS", "HumanAppearance", "make_human_appearance", "HumanSurfaces", "HumanFrameRenderer",
           "PasserBy", "LAYER_DEPTH_BIAS"]

#: Material names, the rows of :attr:`HumanAppearance.albedo`.
MATERIALS = ("skin", "hair", "shirt", "sleeve", "trousers", "shoes", "skirt", "eyes")
#: Layers are drawn this much nearer the camera (metres) than they are (hides skin poking through).
LAYER_DEPTH_BIAS = {"body": 0.0, "tights": 0.005, "skirt": 0.010, "eyes": 0.0}

_PART_MATERIAL = {"head": "skin", "neck": "skin", "torso": "shirt", "upperarm_l": "shirt", "upperarm_r": "shirt",
                  "forearm_l": "sleeve", "forearm_r": "sleeve", "hand_l": "skin", "hand_r": "skin",
                  "thigh_l": "trousers", "thigh_r": "trousers", "shin_l": "trousers", "shin_r": "trousers",
                  "foot_l": "shoes", "foot_r": "shoes"}
_TIGHTS_MATERIAL = dict(_PART_MATERIAL, neck="shirt", hand_l="sleeve", hand_r="sleeve")


@dataclass(frozen=True)
class HumanAppearance:
    """Albedo (M, 3) in [0, 1] of each material of :data:`MATERIALS`."""

    albedo: np.ndarray


def make_human_appearance(rng=None) -> HumanAppearance:
    """Skin, hair and clothing colours drawn from ``rng`` (shirt and trousers at least 0.3 apart in RGB)."""
    gen = as_rng(rng)
    skin = np.array([0.87, 0.66, 0.52]) * gen.uniform(0.45, 1.0)
    hair = np.array([0.25, 0.17, 0.1]) * gen.uniform(0.2, 1.6)
    shirt = gen.uniform(0.15, 0.9, 3)
    trousers = gen.uniform(0.05, 0.5, 3)
    for _ in range(20):  # shirt and trousers apart (RGB distance >= 0.3), as people dress
        if np.linalg.norm(shirt - trousers) >= 0.3:
            break
        trousers = gen.uniform(0.05, 0.5, 3)
    shoes = gen.uniform(0.02, 0.25, 3)
    skirt = gen.uniform(0.1, 0.8, 3)
    eyes = np.array([0.12, 0.1, 0.09])
    alb = np.stack([skin, hair, shirt, 0.85 * shirt, trousers, shoes, skirt, eyes])
    return HumanAppearance(np.clip(alb, 0.0, 1.0))


def _hair(human: MeshBody) -> np.ndarray:
    """(V_body,) bool: head vertices painted as hair (a cap over the top and back of the head)."""
    V = human.body.vertices
    head = human.body.vertex_part == human.part_index("head")
    eye = 0.5 * (human.bone_head[human.bone_index("eye.L")] + human.bone_head[human.bone_index("eye.R")])
    hb = human.bone_head[human.bone_index("head")]
    above = V[:, 2] > eye[2] + 0.035
    back = (V[:, 0] < hb[0] - 0.02) & (V[:, 2] > eye[2] - 0.05)
    return head & (above | back)


@dataclass(frozen=True, eq=False)
class HumanSurfaces:
    """All surfaces of one garment choice as one mesh: rest vertices (V, 3), skin indices and
    weights (V, 4), triangles (T, 3) (surfaces do not share vertices), per-vertex depth bias (V,)
    metres, per-triangle material (T,) int64 (rows of :data:`MATERIALS`), per-triangle body part
    (T,) int64 (``MeshBody.part_names``)."""

    vertices: np.ndarray
    skin_indices: np.ndarray
    skin_weights: np.ndarray
    triangles: np.ndarray
    depth_bias: np.ndarray
    material: np.ndarray
    part: np.ndarray

    @classmethod
    def build(cls, human: MeshBody, garment: str = "none") -> HumanSurfaces:
        V, Ix, Wt, F, bias, mat, part = [], [], [], [], [], [], []
        off = 0
        hair = _hair(human)
        # the waistband: a horizontal line at the spine04 head (rest pose), not the weights' border
        waist = float(human.bone_head[human.bone_index("spine04")][2])
        m = {n: i for i, n in enumerate(MATERIALS)}
        for s in human.surfaces(garment):
            tp = s.triangle_part
            if s.name == "body":
                table = _PART_MATERIAL
                tm = np.array([m[table[human.part_names[p]]] for p in tp])
                tm[hair[s.triangles].sum(axis=1) >= 2] = m["hair"]
                low = (s.vertices[s.triangles, 2] < waist).sum(axis=1) >= 2
                tm[low & (tm == m["shirt"])] = m["trousers"]
            elif s.name == "tights":
                tm = np.array([m[_TIGHTS_MATERIAL[human.part_names[p]]] for p in tp])
                low = (s.vertices[s.triangles, 2] < waist).sum(axis=1) >= 2
                tm[low & (tm == m["shirt"])] = m["trousers"]
            else:
                tm = np.full(len(tp), m["skirt" if s.name == "skirt" else "eyes"])
            V.append(s.vertices)
            Ix.append(s.skin_indices)
            Wt.append(s.skin_weights)
            F.append(s.triangles + off)
            bias.append(np.full(len(s.vertices), LAYER_DEPTH_BIAS[s.name]))
            mat.append(tm)
            part.append(tp)
            off += len(s.vertices)
        return cls(*(np.ascontiguousarray(np.concatenate(a)) for a in (V, Ix, Wt, F, bias, mat, part)))


@njit(cache=True, nogil=True)
def _pixels(tri, bary, F, vshade, tri_mat, box, cid, shade):  # pragma: no cover - numba
    """Material id and interpolated shade of every drawn pixel inside ``box`` (-1 elsewhere)."""
    for v in range(box[2], box[3] + 1):
        for u in range(box[0], box[1] + 1):
            t = tri[v, u]
            if t < 0:
                cid[v, u] = -1
                continue
            cid[v, u] = tri_mat[t]
            shade[v, u] = (bary[v, u, 0] * vshade[F[t, 0]] + bary[v, u, 1] * vshade[F[t, 1]]
                           + bary[v, u, 2] * vshade[F[t, 2]])


@dataclass(frozen=True, eq=False)
class PasserBy:
    """A second person in the background (not in the masks): ``retarget`` (its rig),
    ``poses_at(t)`` (its poses at scene times), ``appearance``."""

    retarget: HumanRetarget
    poses_at: Callable[[np.ndarray], np.ndarray]
    appearance: HumanAppearance


class HumanFrameRenderer:
    """Renders one camera's frames and masks of a MakeHuman person (see the module docstring).

    retarget: poses -> rig; camera; background: :func:`vimocap.synth.scene.make_background`
    (or the ``background`` of an outdoor view); appearance: :func:`make_human_appearance`;
    config: :class:`SceneConfig`; garment: ``none``, ``tights`` or ``skirt``; blur_samples:
    renders averaged per frame (1: no motion blur); shutter: exposure in frame periods (0..1);
    rng: the sensor noise patterns and per-frame noise offsets (call order fixed).
    outdoor: a :class:`vimocap.synth.outdoor.OutdoorView` (its swaying background per frame and
    hard shadows along ``config.light_W``, the sun, instead of the soft floor blobs), with
    ``shadow_strength`` (N,) per frame passed to :meth:`render`; passer_by: a :class:`PasserBy`
    drawn with the person but left out of the mask.
    """

    def __init__(self, retarget: HumanRetarget, camera: Camera, background: Background, appearance: HumanAppearance,
                 config: SceneConfig, rng=None, *, garment: str = "none", blur_samples: int = 1,
                 shutter: float = 0.5, outdoor=None, passer_by: PasserBy | None = None) -> None:
        check_int(blur_samples, "blur_samples", 1, 16)
        if not (isinstance(shutter, (int, float)) and 0.0 <= shutter <= 1.0):
            raise ValueError(f"shutter: expected a fraction of the frame period in [0, 1], got {shutter!r}")
        H, W = camera.height, camera.width
        if background.image.shape != (H, W, 3):
            raise ValueError(f"background: expected an image of shape {(H, W, 3)} for {camera.name}, "
                             f"got {background.image.shape}")
        self.retarget = retarget
        self.camera = camera
        self.background = background
        self.appearance = appearance
        self.config = config
        self.blur_samples = int(blur_samples)
        self.shutter = float(shutter)
        self.outdoor = outdoor
        self.passer_by = passer_by
        self.surfaces = HumanSurfaces.build(retarget.human, garment)
        self._n_subject_tri = len(self.surfaces.triangles)
        albedo = [appearance.albedo]
        if passer_by is not None:
            ps = HumanSurfaces.build(passer_by.retarget.human, "none")
            off = len(self.surfaces.vertices)
            a = self.surfaces
            self._passer_surfaces = ps
            self._all = HumanSurfaces(*(np.concatenate([x, y]) for x, y in (
                (a.vertices, ps.vertices), (a.skin_indices, ps.skin_indices), (a.skin_weights, ps.skin_weights),
                (a.triangles, ps.triangles + off), (a.depth_bias, ps.depth_bias),
                (a.material, ps.material + len(MATERIALS)), (a.part, ps.part))))
            albedo.append(passer_by.appearance.albedo)
        else:
            self._all = self.surfaces
        self._gen = as_rng(rng)
        self._noise = [np.clip(np.round(self._gen.standard_normal((H + _NOISE_PAD, W + _NOISE_PAD, 3))
                                        * config.noise_sigma), -127, 127).astype(np.int8) for _ in range(4)]
        self._zero_noise = np.zeros((H + _NOISE_PAD, W + _NOISE_PAD, 3), dtype=np.int8)
        light = np.asarray(config.light_W, dtype=np.float64)
        self._light_W = light / np.linalg.norm(light)
        self._is_floor = np.ascontiguousarray(np.isfinite(background.floor_xy[..., 0]))
        self._floor_xy = np.ascontiguousarray(np.nan_to_num(background.floor_xy, nan=0.0))
        self._albedo = np.ascontiguousarray(np.concatenate(albedo), dtype=np.float64)

    def _skin(self, transforms, passer_transforms=None) -> np.ndarray:
        s = self.surfaces
        X = skin_vertices(s.vertices, s.skin_indices, s.skin_weights, transforms[None])[0]
        if self.passer_by is not None:
            p = self._passer_surfaces
            X = np.concatenate([X, skin_vertices(p.vertices, p.skin_indices, p.skin_weights,
                                                 passer_transforms[None])[0]])
        return X

    def draw(self, transforms: np.ndarray, passer_transforms: np.ndarray | None = None):
        """Rasterise one rig pose (transforms (B, 3, 4); the passer-by's too, if any): ``(cid (H, W)
        int16 material or -1, shade (H, W) float32, box (4,) int64, raster, vertices (V, 3) in W)``;
        the person's own triangles come first in ``raster.triangle``."""
        s = self._all
        cam = self.camera
        X = self._skin(transforms, passer_transforms)
        n = vertex_normals(X, s.triangles)
        amb = float(self.config.ambient)
        vshade = amb + (1.0 - amb) * np.maximum(n @ self._light_W, 0.0)
        uv, z = project_vertices(cam, X)
        r = rasterize(uv, z - s.depth_bias, s.triangles, cam.width, cam.height, cull_back=True)
        cid = np.full((cam.height, cam.width), -1, dtype=np.int16)
        shade = np.zeros((cam.height, cam.width), dtype=np.float32)
        _pixels(r.triangle, r.bary, s.triangles, vshade, s.material, r.box, cid, shade)
        return cid, shade, r.box, r, X

    def shadow(self, X: np.ndarray) -> np.ndarray:
        """(H, W) bool: ground pixels in the hard shadow of the skinned vertices X (V, 3) along the light."""
        L = self._light_W
        cam = self.camera
        if L[2] <= 1e-3:
            return np.zeros((cam.height, cam.width), dtype=bool)
        Ps = X - (X[:, 2:3] / L[2]) * L[None, :]
        uv, z = project_vertices(cam, Ps)
        return rasterize(uv, z, self._all.triangles, cam.width, cam.height).mask & self._is_floor

    def render(self, frame_times: np.ndarray, poses_at, lighting: Lighting, fps: float, shadow_strength=None):
        """Yield ``(frame (H, W, 3) uint8 RGB, mask (H, W) uint8 0/255)`` for frames at scene times
        ``frame_times`` (N,) s; ``poses_at(t)`` gives poses (..., D) at scene times; ``lighting``
        holds N rows; fps: the frame rate (the exposure is ``shutter / fps``); shadow_strength:
        (N,) darkening of the hard shadows (outdoor only; default 0.55)."""
        t = np.asarray(frame_times, dtype=np.float64).reshape(-1)
        N = t.size
        if lighting.gain.shape != (N, 3) or lighting.gradient.shape != (N, 2):
            raise ValueError(f"lighting: expected gain (N, 3) and gradient (N, 2) for N = {N} frames, "
                             f"got {lighting.gain.shape}, {lighting.gradient.shape}")
        k_sh = np.full(N, 0.55) if shadow_strength is None else np.asarray(shadow_strength, dtype=np.float64)
        if k_sh.shape != (N,):
            raise ValueError(f"shadow_strength: expected ({N},), got {k_sh.shape}")
        S = self.blur_samples
        offs = (np.arange(S) + 0.5) / S - 0.5 if S > 1 else np.zeros(1)
        offs = offs * self.shutter / float(fps)
        cam = self.camera
        H, W = cam.height, cam.width
        model = self.retarget.model
        no_blobs = np.zeros((3, 4))
        no_boxes = np.tile(np.array([-1, -2, -1, -2], dtype=np.int64), (3, 1))
        chunk = 32
        for start in range(0, N, chunk):
            tt = t[start:start + chunk]
            ts = tt[:, None] + offs[None, :]
            poses = poses_at(ts)  # (n, S, D)
            n_c = poses.shape[0]
            rig = self.retarget.pose(poses.reshape(n_c * S, -1))
            T = rig.transforms.reshape((n_c, S) + rig.transforms.shape[1:])
            Tp = None
            if self.passer_by is not None:
                pr = self.passer_by.retarget.pose(self.passer_by.poses_at(ts).reshape(n_c * S, -1))
                Tp = pr.transforms.reshape((n_c, S) + pr.transforms.shape[1:])
            if self.outdoor is None:
                blobs = shadow_blobs(model, poses[:, S // 2], self.config.shadow_strength)
                boxes = _blob_boxes(cam, blobs)
            for i in range(n_c):
                k = start + i
                pat = self._noise[int(self._gen.integers(0, len(self._noise)))]
                dv, du = (int(v) for v in self._gen.integers(0, _NOISE_PAD, 2))
                if self.outdoor is None:
                    bg = self.background.image
                    b_i, x_i = np.ascontiguousarray(blobs[i]), np.ascontiguousarray(boxes[i])
                else:
                    bg = self.outdoor.frame(float(tt[i]))
                    b_i, x_i = no_blobs, no_boxes
                args = (b_i, x_i, np.ascontiguousarray(lighting.gain[k]), np.ascontiguousarray(lighting.gradient[k]),
                        float(cam.cx), float(cam.cy), 0.5 * W)
                frame = np.empty((H, W, 3), dtype=np.uint8)
                mask = np.empty((H, W), dtype=np.uint8)
                acc = np.zeros((H, W, 3), dtype=np.float32) if S > 1 else None
                cover = np.zeros((H, W), dtype=np.int32)
                for j in range(S):
                    cid, shade, box, r, X = self.draw(T[i, j], None if Tp is None else Tp[i, j])
                    bg_j = bg
                    if self.outdoor is not None:
                        sh = self.shadow(X)
                        if np.any(sh):
                            bg_j = bg.copy()
                            bg_j[sh] *= np.float32(1.0 - k_sh[k])
                    _compose(bg_j, self._is_floor, self._floor_xy, self._albedo, cid, shade, box, *args,
                             pat if S == 1 else self._zero_noise, dv if S == 1 else 0, du if S == 1 else 0,
                             frame, mask)
                    cover += (r.triangle >= 0) & (r.triangle < self._n_subject_tri)
                    if acc is not None:  # S > 1
                        acc += frame
                if acc is not None:
                    acc /= S
                    acc += pat[dv:dv + H, du:du + W].astype(np.float32)
                    np.clip(np.round(acc), 0, 255, out=acc)
                    frame = acc.astype(np.uint8)
                mask = np.where(2 * cover >= S, 255, 0).astype(np.uint8)
                yield frame, mask
