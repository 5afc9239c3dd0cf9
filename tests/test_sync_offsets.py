"""The K-camera least-squares solve, rejection of a corrupted pair, propagation delays."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from vimocap.sync import PairMeasurement, propagation_delays, solve_offsets, speed_of_sound
from vimocap.sync.offsets import remove_propagation


def _pairs(off, drift, conf=50.0, noise=0.0, rng=0):
    rng = np.random.default_rng(rng)
    out = []
    for i, j in combinations(range(len(off)), 2):
        # t_i = t_j + o + d t_j  with  t_ref = t_k (1 + drift_k) + off_k
        a_ij = (1 + drift[j]) / (1 + drift[i])
        b_ij = (off[j] - off[i]) / (1 + drift[i])
        out.append(PairMeasurement(i, j, b_ij + noise * rng.standard_normal(), a_ij - 1, conf))
    return out


def test_consistent_solve_with_drift():
    off = [0.0, 2.0, -1.25, 4.5]
    drift = [0.0, 50e-6, -20e-6, 5e-6]
    o, d, acc, rej = solve_offsets(4, _pairs(off, drift))
    np.testing.assert_allclose(o, off, atol=1e-12)
    np.testing.assert_allclose(d, drift, atol=1e-12)
    assert len(acc) == 6 and not rej


def test_rejects_corrupted_pair():
    off = [0.0, 2.0, -1.25, 4.5]
    pairs = _pairs(off, [0.0] * 4, noise=1e-6)
    bad = pairs[3]  # (1, 2)
    pairs[3] = PairMeasurement(bad.i, bad.j, bad.offset + 0.25, bad.drift, bad.confidence)
    o, _d, _acc, rej = solve_offsets(4, pairs)
    assert [(p.i, p.j) for p in rej] == [(1, 2)]
    np.testing.assert_allclose(o, off, atol=1e-5)


def test_three_cameras_low_confidence_pair_is_the_one_rejected():
    off = [0.0, 1.0, 3.0]
    pairs = _pairs(off, [0.0] * 3)
    pairs[2] = PairMeasurement(1, 2, pairs[2].offset + 0.1, 0.0, 9.0)
    o, _, _, rej = solve_offsets(3, pairs)
    assert [(p.i, p.j) for p in rej] == [(1, 2)]
    np.testing.assert_allclose(o, off, atol=1e-9)


def test_unconnected_file_is_nan():
    pairs = [PairMeasurement(0, 1, 1.0), PairMeasurement(0, 2, float("nan"), 0.0, 0.0),
             PairMeasurement(1, 2, float("nan"), 0.0, 0.0)]
    o, _, _, _ = solve_offsets(3, pairs)
    assert o[1] == 1.0 and np.isnan(o[2])


def test_propagation_delay_removed():
    cams = np.array([[0.0, 0.0, 2.0], [6.0, 0.0, 2.0], [0.0, 8.0, 2.5]])
    src = np.array([1.0, 1.0, 1.5])
    c = speed_of_sound(20.0)
    assert c == pytest.approx(343.2, abs=0.2)
    delays = propagation_delays(cams, src, c)
    clock = np.array([0.0, 0.5, -0.2])
    # audio alignment sees the clock offset minus the extra travel time
    measured = [PairMeasurement(i, j, clock[j] - clock[i] - (delays[j] - delays[i]))
                for i, j in combinations(range(3), 2)]
    o, _, _, _ = solve_offsets(3, remove_propagation(measured, delays))
    np.testing.assert_allclose(o, clock, atol=1e-12)
    with pytest.raises(ValueError, match="source_position"):
        propagation_delays(cams, [1.0, 2.0])
