"""Benchmark: the stages of one rendered frame of the MakeHuman person (``--body human``).

Poses a walk, then per frame times: retargeting (FK + bone transforms), skinning and normals of
every drawn vertex, projection through the camera, rasterisation (z-buffer), the per-pixel
shading pass and the scene compositing, at one image size (default 640x480, camera 2.6 m away),
after a warm-up (numba compilation / cache load, not timed). Prints one JSON object with the
median milliseconds per stage over ``--frames`` frames and the machine's load.

    python benchmarks/human_render.py [--width 640 --height 480] [--frames 50] [--garment none]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from vimocap.body.mesh import load_human, skin_vertices, vertex_normals
from vimocap.synth.clips import resolve_motion
from vimocap.synth.human import HumanFrameRenderer, _pixels, make_human_appearance
from vimocap.synth.retarget import HumanRetarget
from vimocap.synth.scene import SceneConfig, _compose, make_background
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.raster import project_vertices, rasterize


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--garment", default="none")
    args = ap.parse_args()
    W, H = args.width, args.height
    mot = resolve_motion("walk")
    poses = np.array(mot.trajectory.poses)[: args.frames]
    poses[:, :2] = 0.0
    poses[:, 2] += 0.05
    rt = HumanRetarget(mot.model, load_human(1), poses)
    f = 0.8 * W
    cam = Camera.look_at("c", W, H, intrinsic_matrix(f, f, W / 2, H / 2), [2.6, 0.8, 1.3], [0.0, 0.0, 0.85],
                         dist=[-0.05, 0.01, 0, 0, 0])
    cfg = SceneConfig()
    bg = make_background(cam, cfg, 5.0, [0, 0, 0], np.random.default_rng(0))
    r = HumanFrameRenderer(rt, cam, bg, make_human_appearance(np.random.default_rng(1)), cfg,
                           np.random.default_rng(2), garment=args.garment)
    s = r.surfaces
    light = r._light_W
    frame = np.empty((H, W, 3), np.uint8)
    mask = np.empty((H, W), np.uint8)
    blobs = np.zeros((3, 4))
    boxes = np.full((3, 4), -1, np.int64)
    boxes[:, 1] = -2
    stages = {k: [] for k in ("retarget", "skin_normals", "project", "rasterize", "pixels", "compose", "total")}
    covered = []
    for n in range(-3, len(poses)):  # 3 warm-up frames
        x = poses[max(n, 0)]
        t = [time.perf_counter()]
        T = rt.pose(x[None]).transforms[0]
        t.append(time.perf_counter())
        X = skin_vertices(s.vertices, s.skin_indices, s.skin_weights, T[None])[0]
        nrm = vertex_normals(X, s.triangles)
        vshade = 0.4 + 0.6 * np.maximum(nrm @ light, 0.0)
        t.append(time.perf_counter())
        uv, z = project_vertices(cam, X)
        t.append(time.perf_counter())
        ras = rasterize(uv, z - s.depth_bias, s.triangles, W, H, cull_back=True)
        t.append(time.perf_counter())
        cid = np.full((H, W), -1, np.int16)
        shade = np.zeros((H, W), np.float32)
        _pixels(ras.triangle, ras.bary, s.triangles, vshade, s.material, ras.box, cid, shade)
        t.append(time.perf_counter())
        _compose(bg.image, r._is_floor, r._floor_xy, r._albedo, cid, shade, ras.box, blobs, boxes,
                 np.ones(3), np.zeros(2), W / 2, H / 2, W / 2, r._noise[0], 0, 0, frame, mask)
        t.append(time.perf_counter())
        if n >= 0:
            for k, a, b in zip(stages, t[:-1], t[1:]):
                stages[k].append(1e3 * (b - a))
            stages["total"].append(1e3 * (t[-1] - t[0]))
            covered.append(int(ras.mask.sum()))
    out = {
        "benchmark": "human_render",
        "config": {"width": W, "height": H, "frames": len(poses), "garment": args.garment,
                   "triangles": int(len(s.triangles)), "vertices": int(len(s.vertices))},
        "median_ms": {k: round(float(np.median(v)), 2) for k, v in stages.items()},
        "body_pixels_median": int(np.median(covered)),
        "loadavg": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
