"""Benchmark: the pose manifold and von Mises-Fisher sampling, in one run.

Prints one JSON object:
- reconstruction of N = 1000 particles with 5 tracking sensors (pelvis, shanks, feet) on the
  default humanoid, each particle with its own vMF draw of the sensor orientations, and the
  forward kinematics it needs (the FK of the reconstructed particles, as the tracker does);
  the NumPy reference on the same input for comparison;
- vMF sampling of 1e6 quaternions (S^3) with vimocap and with scipy.stats.vonmises_fisher.

    python benchmarks/manifold.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.stats import vonmises_fisher  # noqa: E402

from vimocap.body import default_humanoid, forward_kinematics  # noqa: E402
from vimocap.geometry import exp_so3, geodesic_angle  # noqa: E402
from vimocap.manifold import reconstruct, reconstruct_reference, split_for_sensors  # noqa: E402
from vimocap.stats import kappa_from_rms_angle, sample_rotation_noise, vmf_sample  # noqa: E402

SEGMENTS = ("pelvis", "r_shank", "l_shank", "r_foot", "l_foot")


def best(fn, repeats):
    fn()
    out = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--particles", type=int, default=1000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    model = default_humanoid()
    sensors = [(f"imu_{s}", s, exp_so3(rng.normal(size=3))) for s in SEGMENTS]
    split = split_for_sensors(model, sensors)
    n = args.particles
    x_true = model.zero_pose()
    x_true[2] = 0.9
    R, _ = forward_kinematics(model, x_true)
    R_IS = np.stack([R[model.segment_index(seg)] @ R_BS for _, seg, R_BS in sensors])
    sigma = np.deg2rad(2.5)
    draws = sample_rotation_noise(R_IS, sigma, size=n, rng=rng)  # (n, 5, 3, 3): one draw per particle
    particles = x_true + rng.normal(scale=0.05, size=(n, model.n_dofs))

    def manifold_step():
        res = reconstruct(split, particles, draws)
        forward_kinematics(model, res.poses)
        return res

    res = manifold_step()
    R2, _ = forward_kinematics(model, res.poses)
    virt = np.stack([R2[:, model.segment_index(seg)] @ R_BS for _, seg, R_BS in sensors], axis=1)
    err = geodesic_angle(virt, draws)
    out = {
        "benchmark": "manifold",
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
        "reconstruct": {
            "particles": n,
            "tracking_sensors": len(sensors),
            "ms_reconstruct_plus_fk": best(manifold_step, args.repeats) * 1e3,
            "ms_reconstruct_only": best(lambda: reconstruct(split, particles, draws), args.repeats) * 1e3,
            "ms_fk_only": best(lambda: forward_kinematics(model, particles), args.repeats) * 1e3,
            "ms_numpy_reference": best(lambda: reconstruct_reference(split, particles, draws), 2) * 1e3,
            "feasible_fraction": float(res.feasible.mean()),
            "max_sensor_error_rad_feasible": float(err[res.feasible].max()),
        },
        "vmf_sampling_1e6_quaternions": [],
    }
    mu = np.array([0.5, 0.5, 0.5, 0.5])
    for sig_deg in (2.0, 10.0):
        kappa = float(kappa_from_rms_angle(np.deg2rad(sig_deg)))
        t_v = best(lambda kappa=kappa: vmf_sample(mu, kappa, 1_000_000, rng=1), 3)
        dist = vonmises_fisher(mu, kappa)
        t_s = best(lambda dist=dist: dist.rvs(1_000_000, random_state=1), 3)
        out["vmf_sampling_1e6_quaternions"].append(
            {"rms_angle_deg": sig_deg, "kappa": kappa, "vimocap_s": t_v, "scipy_s": t_s, "speedup": t_s / t_v}
        )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
