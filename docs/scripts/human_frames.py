"""Write the example frames of docs/synth-human.md (``docs/img/synth_human_*.png``): the MakeHuman
person (and outdoors, with a passer-by) and the capsule body in the same walk pose, seen by two cameras of the synthetic room (without sensor noise, to keep the PNGs small).
Run from the repository root: ``PYTHONPATH=src python docs/scripts/human_frames.py``."""

from __future__ import annotations

import sys

import cv2
import numpy as np

from vimocap.body.mesh import load_human
from vimocap.synth.clips import resolve_motion
from vimocap.synth.human import HumanFrameRenderer, PasserBy, make_human_appearance
from vimocap.synth.motion import PathConfig, build_scene_motion
from vimocap.synth.outdoor import OutdoorConfig, make_outdoor_view, sun_direction
from vimocap.synth.retarget import HumanRetarget
from vimocap.synth.scene import FrameRenderer, SceneConfig, make_appearance, make_background, make_lighting
from vimocap.vision.camera import Camera, intrinsic_matrix

W, H = 480, 360


def main(out: str = "docs/img") -> None:
    mot = resolve_motion("walk")
    model = mot.model
    scene = build_scene_motion(model, mot.trajectory, -0.5, 4.0, path=PathConfig(heading=0.0, path="straight"),
                               rng=np.random.default_rng(0))
    t = np.array([2.62])
    x = scene.poses_at(t)
    c = x[0, :3]
    cfg = SceneConfig(noise_sigma=0.0)  # no sensor noise: small PNGs
    cams = [Camera.look_at("front", W, H, intrinsic_matrix(375.0, 375.0, W / 2, H / 2), c * np.r_[1, 1, 0] + [2.3, 1.0, 1.5],
                           [c[0], c[1], 0.85]),
            Camera.look_at("side", W, H, intrinsic_matrix(375.0, 375.0, W / 2, H / 2), c * np.r_[1, 1, 0] + [0.2, -2.6, 1.2],
                           [c[0], c[1], 0.85])]
    probe = scene.poses_at(np.arange(-0.5, 4.0, 0.05))
    light = make_lighting(t, None, cfg, np.random.default_rng(2))
    for tag, person, garment in (("F2", 1, "none"), ("M2_skirt", 4, "skirt"), ("F2_tights", 1, "tights")):
        rt = HumanRetarget(model, load_human(person), probe)
        row = []
        for cam in cams:
            bg = make_background(cam, cfg, 6.0, [c[0], c[1], 0.0], np.random.default_rng(5))
            r = HumanFrameRenderer(rt, cam, bg, make_human_appearance(np.random.default_rng(11)), cfg,
                                   np.random.default_rng(1), garment=garment, blur_samples=3)
            row.append(next(r.render(t, scene.poses_at, light, 50.0))[0])
        cv2.imwrite(f"{out}/synth_human_{tag}.png", np.concatenate(row, axis=1)[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    # outdoors: sun, hard shadows, swaying trees, a passer-by behind the subject (front camera)
    sun = sun_direction(np.random.default_rng(4))
    ocfg = SceneConfig(noise_sigma=0.0, light_W=tuple(sun))
    oc = OutdoorConfig()
    rt = HumanRetarget(model, load_human(1), probe)
    prt = HumanRetarget(model, load_human(4), probe)
    back = cams[0].center_W[:2] - c[:2]
    back = -back / np.linalg.norm(back)

    def passer(tt):
        out = scene.poses_at(np.asarray(tt) + 0.5)
        out[..., :2] += 6.0 * back + 2.0 * np.array([-back[1], back[0]]) - (scene.poses_at(t + 0.5)[0, :2] - c[:2])
        return out

    row = []
    for cam in cams:
        view = make_outdoor_view(cam, oc, 11.0, [c[0], c[1], 0.0], sun, ocfg.ambient, np.random.default_rng(5))
        r = HumanFrameRenderer(rt, cam, view.background, make_human_appearance(np.random.default_rng(11)), ocfg,
                               np.random.default_rng(1), outdoor=view,
                               passer_by=PasserBy(prt, passer, make_human_appearance(np.random.default_rng(12))))
        row.append(next(r.render(t, scene.poses_at, light, 50.0, np.array([oc.shadow_strength])))[0])
    cv2.imwrite(f"{out}/synth_human_outdoor.png", np.concatenate(row, axis=1)[..., ::-1],
                [cv2.IMWRITE_PNG_COMPRESSION, 9])
    row = []
    for cam in cams:
        bg = make_background(cam, cfg, 6.0, [c[0], c[1], 0.0], np.random.default_rng(5))
        r = FrameRenderer(model, cam, bg, make_appearance(model, np.random.default_rng(11)), cfg, np.random.default_rng(1))
        row.append(next(r.render(x, light))[0])
    cv2.imwrite(f"{out}/synth_capsules.png", np.concatenate(row, axis=1)[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


if __name__ == "__main__":
    main(*sys.argv[1:])
