"""IK self-check: solve random 3-DoF joint targets and report the round-trip errors."""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

import numpy as np

from vimocap._validate import as_rng
from vimocap.geometry.rotations import axis_angle_to_matrix
from vimocap.ik.three_axis import three_axis_ik

log = logging.getLogger(__name__)

#: The axis orders of the body model's 3-DoF joints, plus proper-Euler and skewed axes.
_AXIS_SETS = {
    "zyx": np.eye(3)[[2, 1, 0]],
    "xyz": np.eye(3),
    "zxz (proper Euler)": np.eye(3)[[2, 0, 2]],
}


@dataclass(frozen=True)
class SelfCheckRow:
    axes: str
    targets: int
    two_solutions: int
    least_squares: int
    max_fk_error: float
    max_angle_error_rad: float
    us_per_target: float


def _fk(W, th):
    return (
        axis_angle_to_matrix(W[0], th[..., 0]) @ axis_angle_to_matrix(W[1], th[..., 1]) @ axis_angle_to_matrix(W[2], th[..., 2])
    )


def run_selfcheck(n: int = 100_000, rng=None) -> list[SelfCheckRow]:
    """Draw ``n`` random joint angles per axis set, FK -> IK -> FK, and measure.

    Returns one row per axis set: the worst FK error of every returned solution, the worst
    distance (radians, wrapped) from the generating angles to the nearest solution, and the
    time per target of :func:`three_axis_ik` (both solutions).
    """
    if n < 1:
        raise ValueError(f"n: expected a positive number of targets, got {n}")
    rng = as_rng(rng)
    rows = []
    skew = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    axis_sets = dict(_AXIS_SETS)
    axis_sets["random orthogonal"] = skew.T
    for name, W in axis_sets.items():
        th = rng.uniform(-np.pi, np.pi, size=(n, 3))
        R = _fk(W, th)
        three_axis_ik(W[0], W[1], W[2], R[:100])  # compile or load the numba cache outside the timing
        t0 = time.perf_counter()
        res = three_axis_ik(W[0], W[1], W[2], R)
        dt = time.perf_counter() - t0
        count, is_ls = np.asarray(res.count), np.asarray(res.is_ls)  # arrays for a batch of targets
        fk_err = 0.0
        ang_err = np.full(n, np.inf)
        for j in range(2):
            ok = j < count
            if ok.any():
                fk_err = max(fk_err, float(np.abs(_fk(W, res.angles[ok, j]) - R[ok]).max()))
                d = np.abs((res.angles[:, j] - th + np.pi) % (2 * np.pi) - np.pi).max(axis=1)
                ang_err = np.where(ok, np.minimum(ang_err, d), ang_err)
        rows.append(
            SelfCheckRow(
                axes=name,
                targets=n,
                two_solutions=int((count == 2).sum()),
                least_squares=int(is_ls.sum()),
                max_fk_error=fk_err,
                max_angle_error_rad=float(ang_err.max()),
                us_per_target=dt / n * 1e6,
            )
        )
        log.info("selfcheck %s: %s", name, rows[-1])
    return rows


def rows_as_dicts(rows: list[SelfCheckRow]) -> list[dict]:
    return [asdict(r) for r in rows]
