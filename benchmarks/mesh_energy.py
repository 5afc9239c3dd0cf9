"""Mesh image-energy benchmark: a triangle-mesh body against the capsule model, same particles and cameras.

Prints JSON: the default humanoid seen by four cameras round it at 200x112 pixels (the tracker's
working resolution), the observation a walking-like pose's capsule silhouettes with the distance
transform of their Canny edges (the chamfer term on, as in tracking). The mesh body is the same
humanoid with each capsule made a closed triangle mesh (a stretched UV sphere, posed by the
capsule's segment), at about 1500, 3000 and 6000 triangles in all. For P particles spread about
the pose: the best and median wall time (ms) per call of ``image_energy`` (capsules) and of
``mesh_image_energy`` (numba, parallel over particles; the projections done beforehand), of their
projections (``project_capsules``, ``project_mesh``) and of the moving-limb variants for the left
arm, the best and median of ``--repeats`` rounds (every case once per round, after a warm-up
round, so that a busy machine slows them alike), with the mesh / capsule ratios.
Run: ``python benchmarks/mesh_energy.py [--particles P] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numba
import numpy as np

from vimocap.body.fk import forward_kinematics
from vimocap.vision.energy import image_energy, image_energy_moving, moving_base
from vimocap.vision.mesh_energy import mesh_image_energy, mesh_image_energy_moving, mesh_moving_base
from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes, triangle_flags
from vimocap.vision.render import project_capsules, render_silhouettes

# the same cameras and pose as the capsule energy's benchmark (run as a script: benchmarks/ is on sys.path)
from energy import H, W, scene  # noqa: E402
#: (longitudes, latitude bands) per capsule mesh: 2 n_lon (n_lat - 1) triangles each, 15 capsules
RESOLUTIONS = ((10, 6), (20, 6), (20, 11))




def capsule_mesh(p0, p1, r, n_lon, n_lat):
    """A closed capsule (axis p0 -> p1, radius r) as vertices (V, 3) and triangles (F, 3),
    counter-clockwise seen from outside: a UV sphere of radius r split at its equator."""
    th = np.arange(1, n_lat) * np.pi / n_lat
    ph = np.arange(n_lon) * 2 * np.pi / n_lon
    ring = np.stack([np.outer(np.sin(th), np.cos(ph)), np.outer(np.sin(th), np.sin(ph)),
                     np.outer(np.cos(th), np.ones(n_lon))], axis=-1).reshape(-1, 3)
    unit = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    axis = np.asarray(p1, float) - np.asarray(p0, float)
    L = float(np.linalg.norm(axis))
    z = axis / L if L > 1e-9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    frame = np.stack([x, np.cross(z, x), z], axis=1)  # columns: the local axes
    local = r * unit + np.outer(np.where(unit[:, 2] > 0, 0.5 * L, -0.5 * L), [0.0, 0.0, 1.0])
    V = local @ frame.T + 0.5 * (np.asarray(p0) + np.asarray(p1))
    ringi = 1 + np.arange((n_lat - 1) * n_lon).reshape(n_lat - 1, n_lon)
    nxt = np.roll(ringi, -1, axis=1)
    south = len(unit) - 1
    F = [np.stack([np.zeros(n_lon, int), ringi[0], nxt[0]], axis=1),
         np.stack([np.full(n_lon, south), nxt[-1], ringi[-1]], axis=1)]
    for k in range(n_lat - 2):
        F += [np.stack([ringi[k], ringi[k + 1], nxt[k + 1]], axis=1), np.stack([ringi[k], nxt[k + 1], nxt[k]], axis=1)]
    F = np.concatenate(F)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    inward = np.einsum("ij,ij->i", n, V[F].mean(axis=1) - 0.5 * (np.asarray(p0) + np.asarray(p1))) < 0
    F[inward] = F[inward][:, ::-1]
    return V, F


def body_mesh(model, n_lon, n_lat):
    """The model's capsules as one mesh: segment-frame vertices (V, 3), their segments (V,), triangles (F, 3)."""
    seg, p0, p1, r = model.capsule_arrays()
    Vs, Fs, Ss, off = [], [], [], 0
    for k in range(seg.size):
        V, F = capsule_mesh(p0[k], p1[k], r[k], n_lon, n_lat)
        Vs.append(V)
        Fs.append(F + off)
        Ss.append(np.full(len(V), seg[k]))
        off += len(V)
    return np.concatenate(Vs), np.concatenate(Ss), np.concatenate(Fs)


def pose_mesh(model, x, local, vseg):
    R_WB, p_W = forward_kinematics(model, x)
    return np.einsum("pvij,vj->pvi", R_WB[:, vseg], local) + p_W[:, vseg]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=200, help="particles per energy call (default 200)")
    ap.add_argument("--repeats", type=int, default=20, help="timed rounds of every case after a warm-up (default 20)")
    args = ap.parse_args()
    model, rng, cams, truth, obs, weights = scene()
    n = args.particles
    x = np.repeat(truth[None], n, axis=0)
    x[:, 3:] += rng.normal(0.0, 0.05, (n, model.n_dofs - 3))
    arm_dofs = [i for i, d in enumerate(model.dof_names) if d.startswith(("l_shoulder", "l_elbow"))]
    arm_segs = [model.segment_index(s) for s in ("l_upper_arm", "l_forearm")]
    xa = np.repeat(truth[None], n, axis=0)
    xa[:, arm_dofs] += rng.normal(0.0, 0.2, (n, len(arm_dofs)))

    proj = project_capsules(model, cams, x)
    proj_a = project_capsules(model, cams, xa)
    moving = np.isin(model.capsule_arrays()[0], arm_segs)
    base = moving_base(proj_a, obs, moving, weights)
    cases = {("capsules", "energy_ms"): lambda: image_energy(proj, obs, weights),
             ("capsules", "project_ms"): lambda: project_capsules(model, cams, x),
             ("capsules", "moving_arm_energy_ms"): lambda: image_energy_moving(proj_a, obs, moving, weights, base=base)}
    cap = {"capsules": int(moving.size),
           "silhouette_px_per_camera": float(render_silhouettes(proj).reshape(n * len(cams), -1).sum(axis=1).mean())}
    meshes = {}
    for n_lon, n_lat in RESOLUTIONS:
        local, vseg, F = body_mesh(model, n_lon, n_lat)
        X = pose_mesh(model, x, local, vseg)
        pm = project_mesh(X, F, cams)
        pm_a = project_mesh(pose_mesh(model, xa, local, vseg), F, cams)
        tri_moving = triangle_flags(np.isin(vseg, arm_segs), F)
        mbase = mesh_moving_base(pm_a, obs, tri_moving, weights)
        key = int(len(F))
        meshes[key] = {"triangles": key, "vertices": int(len(local)),
                       "silhouette_px_per_camera": float(render_mesh_silhouettes(pm).reshape(n * len(cams), -1)
                                                         .sum(axis=1).mean()),
                       "mean_abs_energy_diff_to_capsules": round(float(np.abs(mesh_image_energy(pm, obs, weights)
                                                                            - image_energy(proj, obs, weights)).mean()), 4)}
        cases[(key, "energy_ms")] = lambda pm=pm: mesh_image_energy(pm, obs, weights)
        cases[(key, "project_ms")] = lambda X=X, F=F: project_mesh(X, F, cams)
        cases[(key, "moving_arm_energy_ms")] = lambda pm_a=pm_a, t=tri_moving, b=mbase: mesh_image_energy_moving(
            pm_a, obs, t, weights, base=b)
    # every case once per round (warm-up round first), so that a busy machine slows them alike
    for fn in cases.values():
        fn()
    times: dict = {k: [] for k in cases}
    for _ in range(args.repeats):
        for k, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(1e3 * (time.perf_counter() - t0))
    for (who, what), ts in times.items():
        (cap if who == "capsules" else meshes[who])[what] = [round(float(np.min(ts)), 3), round(float(np.median(ts)), 3)]
    out = {"model": model.name, "particles": n, "cameras": len(cams), "size": [W, H],
           "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
           "numba_threads": numba.get_num_threads(), "repeats": args.repeats,
           "timings": "[best, median] ms per call", "capsules": cap, "meshes": list(meshes.values())}
    for row in out["meshes"]:
        row["energy_ratio_to_capsules"] = round(row["energy_ms"][0] / cap["energy_ms"][0], 2)
        row["energy_plus_projection_ratio"] = round((row["energy_ms"][0] + row["project_ms"][0])
                                                    / (cap["energy_ms"][0] + cap["project_ms"][0]), 2)
        row["moving_arm_ratio_to_capsules"] = round(row["moving_arm_energy_ms"][0] / cap["moving_arm_energy_ms"][0], 2)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
