"""three_axis_ik: round trips, both branches, gimbal lock, least squares, kernel vs reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ik_helpers import angles, fk3, random_rotation, rot, seeds, unit, wrap

from vimocap.geometry import project_to_so3
from vimocap.ik import three_axis_ik, three_axis_ik_reference

FK_TOL = 1e-12


def orthogonal_axes(rng, proper_euler=False):
    """Rows w1, w2, w3 of a random rotation, in a random order (w3 = w1 for proper Euler)."""
    Q = random_rotation(rng)
    order = rng.permutation(3)
    w1, w2, w3 = Q[:, order[0]], Q[:, order[1]], Q[:, order[2]]
    return (w1, w2, w1.copy()) if proper_euler else (w1, w2, w3)


def general_axes(rng):
    while True:
        w1, w2, w3 = unit(rng), unit(rng), unit(rng)
        if np.linalg.norm(np.cross(w1, w2)) > 0.2 and np.linalg.norm(np.cross(w2, w3)) > 0.2:
            return w1, w2, w3


def fk_err(w1, w2, w3, th, R):
    return np.abs(fk3(w1, w2, w3, th) - R).max()


def lock_distance(w1, w2, w3, th2):
    """|sin| of the angle between w1 and rot(w2, th2) w3: zero at gimbal lock."""
    return np.linalg.norm(np.cross(w1, rot(w2, th2) @ w3))


@given(seeds, angles, angles, angles, st.booleans())
def test_round_trip_orthogonal_axes(seed, t1, t2, t3, proper):
    rng = np.random.default_rng(seed)
    w1, w2, w3 = orthogonal_axes(rng, proper)
    R = fk3(w1, w2, w3, (t1, t2, t3))
    res = three_axis_ik(w1, w2, w3, R)
    assert not res.is_ls
    assert res.angles.shape == (2, 3)
    n = int(res.count)
    assert n in (1, 2)
    for j in range(n):
        assert fk_err(w1, w2, w3, res.angles[j], R) < FK_TOL
    assert np.all(np.isnan(res.angles[n:]))
    # FK then IK then FK: the generating angles are among the solutions (away from gimbal lock)
    if lock_distance(w1, w2, w3, t2) > 1e-6:
        assert n == 2
        d = [np.abs(wrap(res.angles[j] - [t1, t2, t3])).max() for j in range(2)]
        assert min(d) < 1e-9


@given(seeds, angles, angles, angles)
def test_round_trip_general_axes(seed, t1, t2, t3):
    rng = np.random.default_rng(seed)
    w1, w2, w3 = general_axes(rng)
    R = fk3(w1, w2, w3, (t1, t2, t3))
    res = three_axis_ik(w1, w2, w3, R)
    assert not res.is_ls
    for j in range(int(res.count)):
        assert fk_err(w1, w2, w3, res.angles[j], R) < FK_TOL
    if lock_distance(w1, w2, w3, t2) > 1e-6:
        d = [np.abs(wrap(res.angles[j] - [t1, t2, t3])).max() for j in range(int(res.count))]
        assert min(d) < 1e-8


@given(seeds, st.sampled_from([0.0, 1e-15, -1e-15, 1e-13, -1e-13, 1e-12, -1e-12, 3e-9]), angles, angles)
def test_accurate_at_and_near_gimbal_lock(seed, eps, t1, t3):
    rng = np.random.default_rng(seed)
    proper = bool(rng.integers(2))
    w1, w2, w3 = orthogonal_axes(rng, proper)
    t2_lock = 0.0 if proper else np.pi / 2 * rng.choice([-1, 1])
    # make the singular value exact for this axis order: w1 parallel to rot(w2, t2) w3
    if not proper:
        cand = [np.pi / 2, -np.pi / 2]
        t2_lock = min(cand, key=lambda a: lock_distance(w1, w2, w3, a))
    R = fk3(w1, w2, w3, (t1, t2_lock + eps, t3))
    res = three_axis_ik(w1, w2, w3, R)
    assert not res.is_ls
    assert int(res.count) >= 1
    for j in range(int(res.count)):
        assert fk_err(w1, w2, w3, res.angles[j], R) < FK_TOL
    assert np.all(np.isfinite(res.angles[0]))


def test_exact_gimbal_lock_has_one_solution():
    w1, w2, w3 = np.eye(3)[[2, 1, 0]]  # Z, Y, X
    R = fk3(w1, w2, w3, (0.3, np.pi / 2, -0.2))
    res = three_axis_ik(w1, w2, w3, R)
    assert res.count == 1 and not res.is_ls
    assert fk_err(w1, w2, w3, res.angles[0], R) < FK_TOL
    # only th1 + th3 ... here th1 - th3 (x maps onto -z side) is determined: check FK, not the split
    assert np.all(np.isnan(res.angles[1]))


def _rots(k, t):
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(t)[:, None, None] * K + (1 - np.cos(t))[:, None, None] * (K @ K)


def _geo(w1, w2, w3, th, R):
    E = fk3(w1, w2, w3, th)
    return np.linalg.norm(E - R)


@settings(max_examples=20)
@given(seeds, st.floats(min_value=0.2, max_value=0.6))
def test_unreachable_target_least_squares_local_minimum(seed, tilt):
    rng = np.random.default_rng(seed)
    w1 = unit(rng)
    perp = np.cross(w1, unit(rng))
    perp /= np.linalg.norm(perp)
    w2 = np.cos(tilt) * w1 + np.sin(tilt) * perp
    w3 = w1.copy()
    # angle(w1, E w3) <= 2 * tilt for every E reachable: ask for more
    R = rot(perp, 2 * tilt + 0.8) @ rot(w1, rng.uniform(-3, 3))
    res = three_axis_ik(w1, w2, w3, R)
    assert res.is_ls and res.count == 1
    th = res.angles[0]
    assert np.all(np.isfinite(th))
    r0 = _geo(w1, w2, w3, th, R)
    for i in range(3):
        for d in (-1e-9, 1e-9):
            t = th.copy()
            t[i] += d
            assert _geo(w1, w2, w3, t, R) >= r0 - 1e-14
    # and no worse than a coarse global search over the reachable set
    g = np.linspace(-np.pi, np.pi, 37)
    A, B, C = (x.ravel() for x in np.meshgrid(g, g, g[::4], indexing="ij"))
    E = np.einsum("nij,njk,nkl->nil", _rots(w1, A), _rots(w2, B), _rots(w3, C))
    best = np.sqrt(((E - R) ** 2).sum(axis=(1, 2))).min()
    assert r0 <= best + 1e-9


@given(seeds, st.floats(min_value=1e-9, max_value=1e-5))
def test_noisy_targets_are_projected_first(seed, noise):
    rng = np.random.default_rng(seed)
    w1, w2, w3 = orthogonal_axes(rng)
    R = random_rotation(rng) + noise * rng.normal(size=(3, 3))
    res = three_axis_ik(w1, w2, w3, R)
    P = project_to_so3(R)
    assert not res.is_ls
    for j in range(int(res.count)):
        assert fk_err(w1, w2, w3, res.angles[j], P) < FK_TOL


@pytest.mark.parametrize("n", [1, 7, 64, 500])
def test_kernel_matches_numpy_reference(n):
    rng = np.random.default_rng(n)
    w1, w2, w3 = general_axes(rng)
    th = rng.uniform(-np.pi, np.pi, size=(n, 3))
    R = np.stack([fk3(w1, w2, w3, t) for t in th])
    R[::5] += 1e-7 * rng.normal(size=R[::5].shape)  # some noisy ones take the projection path
    fast = three_axis_ik(w1, w2, w3, R)
    ref = three_axis_ik_reference(w1, w2, w3, R)
    np.testing.assert_array_equal(fast.count, ref.count)
    np.testing.assert_array_equal(fast.is_ls, ref.is_ls)
    both = ~np.isnan(ref.angles)
    np.testing.assert_array_equal(both, ~np.isnan(fast.angles))
    np.testing.assert_allclose(wrap(fast.angles[both] - ref.angles[both]), 0.0, atol=1e-10)


def test_single_target_path_matches_batch_path():
    rng = np.random.default_rng(3)
    w1, w2, w3 = orthogonal_axes(rng)
    R = np.stack([random_rotation(rng) for _ in range(100)])
    batch = three_axis_ik(w1, w2, w3, R)
    for i in range(0, 100, 9):
        one = three_axis_ik(w1, w2, w3, R[i])
        np.testing.assert_allclose(one.angles, batch.angles[i], atol=1e-14)
        assert one.count == batch.count[i] and one.is_ls == batch.is_ls[i]


def test_single_target_fast_path_takes_any_layout_and_type():
    """The single-target call (numba with float64 signatures) against the batch path for
    inputs it must hand on or accept: ints, lists, Fortran order, strided views, noisy
    targets, non-unit axes and a least-squares target of non-orthogonal axes."""
    rng = np.random.default_rng(5)
    w1, w2, w3 = np.eye(3)[[2, 1, 0]]
    R = random_rotation(rng)
    noisy = R + 1e-6 * rng.normal(size=(3, 3))
    strided = np.zeros((3, 6))
    strided[:, ::2] = R
    skew = (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.6, 0.8]), np.array([1.0, 0.0, 0.0]))
    cases = [
        ((w1, w2, w3), R),
        ((w1.astype(int), w2.astype(int), w3.astype(int)), R),
        ((list(w1), list(w2), list(w3)), R.tolist()),
        ((w1, w2, w3), np.asfortranarray(R)),
        ((w1, w2, w3), strided[:, ::2]),
        ((w1, w2, w3), noisy),
        ((3 * w1, 0.5 * w2, w3), R),
        (skew, R),
    ]
    for axes, target in cases:
        one = three_axis_ik(*axes, target)
        batch = three_axis_ik(*(np.asarray(a, float)[None] for a in axes), np.asarray(target, float)[None])
        assert type(one.count) is int and type(one.is_ls) is bool
        assert one.count == batch.count[0] and one.is_ls == batch.is_ls[0]
        np.testing.assert_allclose(one.angles, batch.angles[0], atol=1e-12, equal_nan=True)
    assert any(three_axis_ik(*skew, random_rotation(rng)).is_ls for _ in range(50))


def test_batch_shapes_and_per_target_axes():
    rng = np.random.default_rng(4)
    axes = [orthogonal_axes(rng) for _ in range(6)]
    W = np.array(axes).reshape(2, 3, 3, 3)  # (2, 3) batch of axis triples
    th = rng.uniform(-3, 3, size=(2, 3, 3))
    R = np.array([[fk3(*W[a, b], th[a, b]) for b in range(3)] for a in range(2)])
    res = three_axis_ik(W[..., 0, :], W[..., 1, :], W[..., 2, :], R)
    assert res.angles.shape == (2, 3, 2, 3) and res.count.shape == (2, 3) and res.is_ls.shape == (2, 3)
    for a in range(2):
        for b in range(3):
            one = three_axis_ik(*W[a, b], R[a, b])
            np.testing.assert_allclose(res.angles[a, b], one.angles, atol=1e-14)
    # shared axes broadcast against a batch of targets
    res2 = three_axis_ik(*axes[0], R)
    assert res2.angles.shape == (2, 3, 2, 3)


def test_non_unit_axes_are_normalised():
    w1, w2, w3 = np.eye(3)[[2, 1, 0]]
    R = fk3(w1, w2, w3, (0.1, 0.2, 0.3))
    a = three_axis_ik(w1, w2, w3, R)
    b = three_axis_ik(3 * w1, 0.5 * w2, 7 * w3, R)
    np.testing.assert_allclose(a.angles, b.angles, atol=1e-14)


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.zeros(3), [0, 1.0, 0], [1.0, 0, 0], np.eye(3)), "w1"),
        (([0, 0, 1.0], [0, 0, 2.0], [1.0, 0, 0], np.eye(3)), "w1, w2"),
        (([0, 0, 1.0], [1.0, 0, 0], [-3.0, 0, 0], np.eye(3)), "w2, w3"),
        (([0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0], np.diag([1.0, 1.0, -1.0])), "det"),
        (([0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0], np.full((3, 3), np.nan)), "R"),
        (([0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0], np.eye(4)), "R"),
        (([0, 0, 1.0], [0, 1.0, np.inf], [1.0, 0, 0], np.eye(3)), "w2"),
        (([[0, 0, 1.0]] * 2, [0, 1.0, 0], [1.0, 0, 0], np.stack([np.eye(3)] * 3)), "broadcast"),
    ],
)
def test_bad_input_raises_value_error_naming_argument(args, match):
    with pytest.raises(ValueError, match=match):
        three_axis_ik(*args)
    with pytest.raises(ValueError, match=match):
        three_axis_ik(*[np.asarray(a, dtype=float) for a in args])
