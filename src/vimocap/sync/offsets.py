"""Consistent clock offsets and drifts of K recordings from pairwise measurements.

Each file ``k`` maps to the reference timeline affinely, ``t_ref = a_k t_k + b_k`` with
``a_k = 1 + drift_k`` and ``b_k = offset_k`` (``a_ref = 1``, ``b_ref = 0``). A pair measurement
``(i, j)`` says ``t_i = a_ij t_j + b_ij``. Composition is exact in two linear least-squares
solves: ``log a_j - log a_i = log a_ij`` first, then ``b_j - b_i = a_i b_ij`` (weights: the
pairs' confidences squared). A pair that disagrees with the others by more than ``reject_tol``
is dropped (the one whose removal best reconciles the rest, ties to the lower confidence)
and the solve repeated, as long as every file stays connected to the reference.

Convention: ``offset_k`` is the time to ADD to file ``k``'s own timestamps to place them on the
reference file's timeline: a file that started recording 2 s after the reference has +2.0.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vimocap._validate import check_positive, check_vectors

log = logging.getLogger(__name__)

#: Speed of sound in dry air at 20 °C, m/s.
SPEED_OF_SOUND = 343.0


@dataclass(frozen=True)
class PairMeasurement:
    """``t_i = t_j + offset + drift * t_j`` measured between files ``i`` and ``j`` (s, dimensionless)."""

    i: int
    j: int
    offset: float
    drift: float = 0.0
    confidence: float = 1.0


def speed_of_sound(temperature_c: float) -> float:
    """Speed of sound in dry air, m/s, at ``temperature_c`` °C: ``331.3 * sqrt(1 + T / 273.15)``."""
    t = float(temperature_c)
    if not -100.0 < t < 100.0:
        raise ValueError(f"temperature_c: expected an air temperature in (-100, 100) °C, got {temperature_c!r}")
    return 331.3 * np.sqrt(1.0 + t / 273.15)


def propagation_delays(camera_positions, source_position, c: float = SPEED_OF_SOUND) -> np.ndarray:
    """``|x_cam - x_src| / c`` for each camera: ``(K,)`` s from ``(K, 3)`` and ``(3,)`` positions in m."""
    cams = check_vectors(camera_positions, "camera_positions")
    if cams.ndim != 2:
        raise ValueError(f"camera_positions: expected shape (K, 3), got {cams.shape}")
    src = check_vectors(source_position, "source_position")
    if src.shape != (3,):
        raise ValueError(f"source_position: expected shape (3,), got {src.shape}")
    c = check_positive(c, "speed_of_sound")
    return np.linalg.norm(cams - src, axis=1) / c


def remove_propagation(pairs: list[PairMeasurement], delays) -> list[PairMeasurement]:
    """Turn audio alignments into clock offsets: ``offset_ij += delay_j - delay_i``.

    The sound reaches camera ``j`` ``delay_j`` after it left the source, so aligning the
    recordings by their sound puts ``j``'s clock ``delay_j - delay_i`` too early against ``i``'s.
    """
    d = np.asarray(delays, dtype=np.float64)
    return [PairMeasurement(p.i, p.j, p.offset + (d[p.j] - d[p.i]) * (1.0 + p.drift), p.drift, p.confidence)
            for p in pairs]


def _connected(n: int, edges, ref: int) -> np.ndarray:
    seen = np.zeros(n, bool)
    seen[ref] = True
    stack = [ref]
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    while stack:
        u = stack.pop()
        for v in adj[u]:
            if not seen[v]:
                seen[v] = True
                stack.append(v)
    return seen


def _solve(n: int, pairs: list[PairMeasurement], ref: int):
    """(a, b, residuals of the offsets) for a connected set of pairs."""
    w = np.array([min(p.confidence, 1e3) ** 2 for p in pairs])
    sw = np.sqrt(w)
    M = np.zeros((len(pairs), n))
    for r, p in enumerate(pairs):
        M[r, p.j] += 1.0
        M[r, p.i] -= 1.0
    keep = [k for k in range(n) if k != ref]
    Mk = M[:, keep] * sw[:, None]
    y = np.array([np.log1p(p.drift) for p in pairs]) * sw
    u = np.zeros(n)
    u[keep] = np.linalg.lstsq(Mk, y, rcond=None)[0]
    a = np.exp(u)
    yb = np.array([a[p.i] * p.offset for p in pairs])
    b = np.zeros(n)
    b[keep] = np.linalg.lstsq(Mk, yb * sw, rcond=None)[0]
    res = M @ b - yb
    return a, b, res


def solve_offsets(n: int, pairs: list[PairMeasurement], *, reference: int = 0, reject_tol: float = 1e-3):
    """Least-squares offsets and drifts of ``n`` files from pair measurements.

    Returns ``(offsets (n,) s, drifts (n,), accepted, rejected)`` where ``accepted`` and
    ``rejected`` are lists of the pairs; a file with no accepted path to the reference gets NaN.
    ``reject_tol`` (s): the largest disagreement of a pair with the solution that is accepted.
    """
    if not 0 <= reference < n:
        raise ValueError(f"reference: expected an index in 0..{n - 1}, got {reference}")
    reject_tol = check_positive(reject_tol, "reject_tol")
    active = [p for p in pairs if np.isfinite(p.offset) and np.isfinite(p.drift) and p.confidence > 0]
    rejected = [p for p in pairs if p not in active]
    while True:
        conn = _connected(n, [(p.i, p.j) for p in active], reference)
        use = [p for p in active if conn[p.i] and conn[p.j]]
        if not use:
            a, b = np.ones(n), np.zeros(n)
            break
        a, b, res = _solve(n, use, reference)
        worst = float(np.max(np.abs(res)))
        if worst <= reject_tol:
            break
        best = None
        for k, p in enumerate(use):
            rest = use[:k] + use[k + 1:]
            if not np.array_equal(_connected(n, [(q.i, q.j) for q in rest], reference), conn):
                continue
            _, _, r2 = _solve(n, rest, reference)
            score = (round(float(np.sum(r2**2)) / reject_tol**2, 6), p.confidence, -abs(res[k]))
            if best is None or score < best[0]:
                best = (score, p)
        if best is None:  # every pair is a bridge: nothing to check it against
            break
        log.info("pair (%d, %d) rejected: disagrees with the others by %.3g s", best[1].i, best[1].j, worst)
        active.remove(best[1])
        rejected.append(best[1])
    conn = _connected(n, [(p.i, p.j) for p in active], reference)
    offsets = np.where(conn, b, np.nan)
    drifts = np.where(conn, a - 1.0, np.nan)
    accepted = [p for p in active if conn[p.i] and conn[p.j]]
    return offsets, drifts, accepted, rejected
