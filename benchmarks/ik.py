"""Benchmark: orientation-only 3R inverse kinematics, vimocap vs eaik, in one run.

Prints one JSON object: per-target time of ``vimocap.ik.three_axis_ik`` for N = 1, 1000
and 100000 random targets (single thread, both solutions), side by side with eaik 1.2.2
(``HPRobot(H=[w1, w2, w3], P=zeros((4, 3)))``: ``.IK(T)`` per target, with and without
reading the solutions, and ``.IK_batched`` with one worker thread), and the worst FK
error of every returned solution for both. Single-target calls are timed in alternating
bursts (best burst of each), so load on a shared machine hits both tools alike.

At N = 100000 it also times per-target axes (``w1, w2, w3`` of shape (N, 3), one joint per
target: the benchmark's joint turned by a random rotation Q_i, with target Q_i R_i Q_i^T so
the workload matches), alternating with the shared-axes call, and reports their ratio and
the speed-up over eaik's shared-axes figures of the same run (eaik has no per-target axes:
one ``HPRobot`` per joint). ``stacked_path_us_per_target`` times the route per-target axes
took before the per-target kernel (NumPy validation, an (N, 3, 3) stack of unit axes, the
precompute per target inside the solve loop), which remains as the kernel's fallback.

    python benchmarks/ik.py [--repeats 5] [--axes zyx|random]

eaik comes with the ``bench`` extra (``pip install -e '.[bench]'``); without it the eaik
columns are null.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from vimocap.geometry import axis_angle_to_matrix  # noqa: E402
from vimocap.ik import three_axis_ik  # noqa: E402
from vimocap.ik.three_axis import _three_axis_ik_stacked  # noqa: E402

try:
    from eaik.IK_HP import HPRobot
except ImportError:  # the bench extra is optional
    HPRobot = None


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def fk(W, th):
    return axis_angle_to_matrix(W[0], th[..., 0]) @ axis_angle_to_matrix(W[1], th[..., 1]) @ axis_angle_to_matrix(
        W[2], th[..., 2]
    )


def fk_error(W, angles, R):
    """Worst |FK(angles) - R| over all non-NaN solution rows; angles (N, k, 3)."""
    worst = 0.0
    for j in range(angles.shape[1]):
        th = angles[:, j]
        ok = ~np.isnan(th).any(axis=1)
        if ok.any():
            worst = max(worst, float(np.abs(fk(W, th[ok]) - R[ok]).max()))
    return worst


def best_time(fn, repeats: int, number: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def interleaved_single(W, R1, repeats):
    """Single-target calls of vimocap and eaik, timed in alternating bursts (best burst each),
    so that load on a shared machine hits both alike."""
    w1, w2, w3 = (np.ascontiguousarray(w) for w in W)
    fns = {"vimocap": lambda: three_axis_ik(w1, w2, w3, R1)}
    if HPRobot is not None:
        robot = HPRobot(H=np.array(W), P=np.zeros((4, 3)))
        T = np.eye(4)
        T[:3, :3] = R1

        def eaik_read():
            s = robot.IK(T)
            return s.Q, s.is_LS

        fns["eaik_ik"] = lambda: robot.IK(T)
        fns["eaik_ik_read"] = eaik_read
    best = {k: np.inf for k in fns}
    for _ in range(40 * repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(100):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / 100 * 1e6)
    return best


def bench_vimocap(W, R, repeats):
    n = R.shape[0]
    res = three_axis_ik(W[0], W[1], W[2], R)
    t = best_time(lambda: three_axis_ik(W[0], W[1], W[2], R), 3 * repeats, max(1, 20000 // n))
    return {"us_per_target": t / n * 1e6, "fk_error": fk_error(W, res.angles, R)}


def fk_error_per_target(W, angles, R):
    """As :func:`fk_error` for per-target axes W (3, N, 3)."""
    worst = 0.0
    for j in range(angles.shape[1]):
        th = angles[:, j]
        ok = ~np.isnan(th).any(axis=1)
        if ok.any():
            Wk = [w[ok] for w in W]
            worst = max(worst, float(np.abs(fk(Wk, th[ok]) - R[ok]).max()))
    return worst


def bench_per_target(W, R, repeats, rng):
    """Per-target axes against shared axes at the same N, timed in alternating calls (best of each)."""
    n = R.shape[0]
    Q = random_rotations(n, rng)
    Wp = [np.ascontiguousarray(Q @ w) for w in W]  # (N, 3) each: joint i turned by Q_i
    Rp = Q @ R @ np.swapaxes(Q, 1, 2)
    fns = {
        "shared": lambda: three_axis_ik(W[0], W[1], W[2], R),
        "per_target": lambda: three_axis_ik(Wp[0], Wp[1], Wp[2], Rp),
        "stacked": lambda: _three_axis_ik_stacked(Wp[0], Wp[1], Wp[2], Rp),
    }
    best = {k: np.inf for k in fns}
    for _ in range(6 * repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / n * 1e6)
    res = three_axis_ik(Wp[0], Wp[1], Wp[2], Rp)
    return {
        "shared_us_per_target": best["shared"],
        "per_target_us_per_target": best["per_target"],
        "per_target_over_shared": best["per_target"] / best["shared"],
        "stacked_path_us_per_target": best["stacked"],
        "stacked_path_over_shared": best["stacked"] / best["shared"],
        "per_target_fk_error": fk_error_per_target(Wp, res.angles, Rp),
    }


def bench_eaik(W, R, repeats):
    if HPRobot is None:
        return None
    n = R.shape[0]
    robot = HPRobot(H=np.array(W), P=np.zeros((4, 3)))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    poses = list(T)
    m = min(n, 20000)

    def loop_ik():
        for i in range(m):
            robot.IK(poses[i])

    def loop_ik_read():
        for i in range(m):
            s = robot.IK(poses[i])
            _ = (s.Q, s.is_LS)

    out = {
        "ik_us_per_target": best_time(loop_ik, repeats, 1) / m * 1e6,
        "ik_read_us_per_target": best_time(loop_ik_read, repeats, 1) / m * 1e6,
    }
    out["ik_batched_us_per_target"] = (
        best_time(lambda: robot.IK_batched(T, num_worker_threads=1), repeats, max(1, 2000 // n)) / n * 1e6
    )
    sols = robot.IK_batched(T, num_worker_threads=1)
    k = max(s.num_solutions() for s in sols) if sols else 1
    ang = np.full((n, max(k, 1), 3), np.nan)
    n_ls = 0
    for i, s in enumerate(sols):
        Q = np.asarray(s.Q).reshape(-1, 3)
        ang[i, : Q.shape[0]] = Q
        n_ls += bool(np.any(s.is_LS))
    out["fk_error"] = fk_error(W, ang, R)
    out["targets_with_ls"] = n_ls
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--axes", choices=["zyx", "random"], default="zyx")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    if args.axes == "zyx":
        W = np.eye(3)[[2, 1, 0]]
    else:
        W = random_rotations(1, rng)[0].T
    W = [np.ascontiguousarray(w) for w in W]
    # warm up (numba compiles or loads its cache)
    three_axis_ik(W[0], W[1], W[2], random_rotations(100, rng))
    three_axis_ik(W[0], W[1], W[2], random_rotations(1, rng)[0])
    results = {
        "benchmark": "three_axis_ik",
        "axes": args.axes,
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
        "eaik_available": HPRobot is not None,
        "sizes": {},
    }
    R1 = np.ascontiguousarray(random_rotations(1, rng)[0])
    single = interleaved_single(W, R1, args.repeats)
    res1 = three_axis_ik(W[0], W[1], W[2], R1)
    row = {"vimocap": {"us_per_target": single["vimocap"], "fk_error": fk_error(W, res1.angles[None], R1[None])}}
    if HPRobot is not None:
        row["eaik"] = {"ik_us_per_target": single["eaik_ik"], "ik_read_us_per_target": single["eaik_ik_read"]}
        row["speedup_vs_eaik_ik_read"] = single["eaik_ik_read"] / single["vimocap"]
        row["speedup_vs_eaik_ik"] = single["eaik_ik"] / single["vimocap"]
    results["sizes"]["1"] = row
    for n in (1000, 100000):
        R = random_rotations(n, rng)
        v = bench_vimocap(W, R, args.repeats)
        e = bench_eaik(W, R, args.repeats)
        row = {"vimocap": v, "eaik": e}
        if e is not None:
            row["speedup_vs_eaik_ik_read"] = e["ik_read_us_per_target"] / v["us_per_target"]
            row["speedup_vs_eaik_batched"] = e["ik_batched_us_per_target"] / v["us_per_target"]
        results["sizes"][str(n)] = row
    p = bench_per_target(W, R, args.repeats, rng)  # R: the N = 100000 targets
    if e is not None:
        p["per_target_speedup_vs_eaik_ik_read"] = e["ik_read_us_per_target"] / p["per_target_us_per_target"]
        p["per_target_speedup_vs_eaik_batched"] = e["ik_batched_us_per_target"] / p["per_target_us_per_target"]
    results["per_target_axes_100000"] = p
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
