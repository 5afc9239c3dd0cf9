"""Image-energy benchmark: the numba kernels vs the NumPy reference at the tracker's working size.

Prints JSON: the default humanoid seen by four cameras round it at 200x112 pixels (the
tracker's working resolution), the observation a walking-like pose's own silhouettes with the
distance transform of their Canny edges (the chamfer term on, as in tracking); for 60 and 150
particles spread about that pose, the best and median wall time (ms) of ``image_energy`` (numba,
parallel over particles), of ``image_energy_moving`` for the left arm (the rest drawn once, as
in the per-limb refinement) and of ``image_energy_reference`` (NumPy, full images), the
microseconds per particle and camera, and the largest difference between the kernels and the
reference. Run: ``python benchmarks/energy.py [--repeats R]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import cv2
import numpy as np

from vimocap.body import default_humanoid
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.energy import (EnergyWeights, FrameObservation, image_energy, image_energy_moving,
                                   image_energy_reference, moving_base)
from vimocap.vision.render import project_capsules, render_silhouettes
from _timing import best_and_median_ms

W, H = 200, 112


def _cameras():
    K = intrinsic_matrix(160.0, 160.0, W / 2 - 0.5, H / 2 - 0.5)
    return [Camera.look_at(f"cam{i}", W, H, K, [4.0 * np.cos(a), 4.0 * np.sin(a), 1.3], [0.0, 0.0, 0.9])
            for i, a in enumerate(np.linspace(0.3, 0.3 + 2 * np.pi, 4, endpoint=False))]


def _pose(model, rng):
    x = model.zero_pose()
    x[2] = 0.95
    names = list(model.dof_names)
    for name, val in (("r_hip_y", -0.4), ("l_hip_y", 0.3), ("r_knee_y", 0.3), ("l_knee_y", 0.6),
                      ("r_shoulder_y", 0.3), ("l_shoulder_y", -0.3), ("r_elbow_y", 0.5), ("l_elbow_y", 0.4)):
        x[names.index(name)] = val
    return x + np.r_[np.zeros(3), rng.normal(0.0, 0.03, model.n_dofs - 3)]


def scene():
    """The default humanoid (model), rng, the four cameras, its pose (truth), its own silhouettes
    with Canny edge distances (obs) and the default weights: the scene both energy benchmarks time."""
    model = default_humanoid()
    rng = np.random.default_rng(0)
    cams = _cameras()
    truth = _pose(model, rng)
    masks = render_silhouettes(project_capsules(model, cams, truth[None]))[0]
    edges = [cv2.Canny(m * 255, 50, 150) for m in masks]
    dt = np.stack([cv2.distanceTransform((e == 0).astype(np.uint8), cv2.DIST_L2, 3) for e in edges])
    return model, rng, cams, truth, FrameObservation(masks, dt), EnergyWeights()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="timed calls per case (default 30)")
    args = ap.parse_args()
    model, rng, cams, truth, obs, weights = scene()
    arm_dofs = [i for i, n in enumerate(model.dof_names) if n.startswith(("l_shoulder", "l_elbow"))]
    arm_segs = [model.segment_index(s) for s in ("l_upper_arm", "l_forearm")]
    moving = np.isin(model.capsule_arrays()[0], arm_segs)
    out = {"model": model.name, "cameras": len(cams), "size": [W, H], "capsules": int(moving.size),
           "silhouette_px_per_camera": float(obs.masks.reshape(len(cams), -1).sum(axis=1).mean()),
           "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
           "numba_threads": os.environ.get("NUMBA_NUM_THREADS"), "results": []}
    for n in (60, 150):
        x = np.repeat(truth[None], n, axis=0)
        x[:, 3:] += rng.normal(0.0, 0.05, (n, model.n_dofs - 3))
        proj = project_capsules(model, cams, x)
        xa = np.repeat(truth[None], n, axis=0)
        xa[:, arm_dofs] += rng.normal(0.0, 0.2, (n, len(arm_dofs)))
        proj_a = project_capsules(model, cams, xa)
        base = moving_base(proj_a, obs, moving, weights)
        full = image_energy(proj, obs, weights)
        arm = image_energy_moving(proj_a, obs, moving, weights, base=base)
        ref_full = image_energy_reference(proj, obs, weights)
        ref_arm = image_energy_reference(proj_a, obs, weights)
        nb_best, nb_med = best_and_median_ms(lambda proj=proj: image_energy(proj, obs, weights), args.repeats)
        mv_best, mv_med = best_and_median_ms(
            lambda proj_a=proj_a, base=base: image_energy_moving(proj_a, obs, moving, weights, base=base), args.repeats)
        np_best, np_med = best_and_median_ms(lambda proj=proj: image_energy_reference(proj, obs, weights),
                                            max(1, args.repeats // 10))
        out["results"].append({
            "particles": n,
            "numba_ms_best": round(nb_best, 3), "numba_ms_median": round(nb_med, 3),
            "numba_us_per_particle_camera": round(1e3 * nb_best / (n * len(cams)), 2),
            "moving_arm_ms_best": round(mv_best, 3), "moving_arm_ms_median": round(mv_med, 3),
            "numpy_reference_ms_best": round(np_best, 2), "numpy_reference_ms_median": round(np_med, 2),
            "speedup_best": round(np_best / nb_best, 1),
            "max_abs_diff": float(max(np.abs(full - ref_full).max(), np.abs(arm - ref_arm).max())),
        })
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
