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


def _mixed_joint_and_target(rng):
    """One joint (raw, non-unit axes) and one target of a kind drawn at random: generic,
    at or near gimbal lock, noisy (projected first), or unreachable (least squares)."""
    kind = rng.integers(6)
    if kind <= 2:
        proper = bool(rng.integers(2))
        w1, w2, w3 = orthogonal_axes(rng, proper)
        t1, t3 = rng.uniform(-np.pi, np.pi, 2)
        if kind == 0:
            t2 = rng.uniform(-np.pi, np.pi)
        else:  # at or within 1e-15 .. 3e-9 of gimbal lock, clear of LOCK_TOL = 1e-12 (where
            # an ulp decides between one solution and two)
            lock = 0.0 if proper else min([np.pi / 2, -np.pi / 2], key=lambda a: lock_distance(w1, w2, w3, a))
            t2 = lock + rng.choice([0.0, 1e-15, -1e-15, 1e-14, -1e-10, 3e-9])
        R = fk3(w1, w2, w3, (t1, t2, t3))
        if kind == 2:
            R = R + 1e-8 * rng.normal(size=(3, 3))
    elif kind == 3:
        w1, w2, w3 = general_axes(rng)
        R = fk3(w1, w2, w3, rng.uniform(-np.pi, np.pi, 3))
    elif kind == 4:  # non-orthogonal axes, w1 and w2 close (but far from the parallel check)
        w1 = unit(rng)
        w2 = unit(rng)
        w2 = w1 + 1e-3 * (w2 - w1 @ w2 * w1)
        w3 = unit(rng)
        R = random_rotation(rng)
    else:  # non-orthogonal axes whose reachable set misses most targets: least squares
        w1 = unit(rng)
        perp = np.cross(w1, unit(rng))
        perp /= np.linalg.norm(perp)
        tilt = rng.uniform(0.2, 0.6)
        w2 = np.cos(tilt) * w1 + np.sin(tilt) * perp
        w3 = w1.copy()
        R = rot(perp, 2 * tilt + 0.8) @ rot(w1, rng.uniform(-3, 3))
    scale = rng.uniform(0.2, 5.0, 3)
    return (scale[0] * np.asarray(w1), scale[1] * np.asarray(w2), scale[2] * np.asarray(w3)), R


@settings(max_examples=40, deadline=None)
@given(seeds, st.sampled_from([2, 9, 63, 64, 130, 300]))
def test_per_target_axes_match_shared_axes_target_by_target(seed, n):
    """The per-target kernel (axes checked and normalised inside) against the shared-axes
    path called with each target's axes alone, to 1e-12. Both sides use the kernel variant
    of the same batch size (scalar atan2 below 64 targets, vectorised above), and n = 300
    crosses a precompute block.

    The two loops may fuse different multiply-adds (LLVM decides per loop), so intermediates
    can differ by an ulp; what each target determines agrees to 1e-12: the angles where the
    split of th1 and th3 is determined (w1 and rot(w2, th2) w3 at least 1e-3 from parallel);
    at and near gimbal lock th2 and the rotation the angles give (an ulp moves the split
    along the lock family); for least-squares targets the distance to R (their minima are
    flat: the angles agree to about 1e-9).
    """
    rng = np.random.default_rng(seed)
    joints, targets = zip(*(_mixed_joint_and_target(rng) for _ in range(n)))
    W = np.array(joints)  # (n, 3 axes, 3)
    R = np.array(targets)
    res = three_axis_ik(W[:, 0], W[:, 1], W[:, 2], R)
    width = 64 if n >= 64 else 1
    for i in range(n):
        one = three_axis_ik(*W[i], np.broadcast_to(R[i], (width, 3, 3)))
        assert res.count[i] == one.count[0] and res.is_ls[i] == one.is_ls[0]
        np.testing.assert_array_equal(np.isnan(res.angles[i]), np.isnan(one.angles[0]))
        u1, u2, u3 = (w / np.linalg.norm(w) for w in W[i])
        P = project_to_so3(R[i])
        for j in range(int(one.count[0])):
            a, b = res.angles[i, j], one.angles[0, j]
            if one.is_ls[0]:
                assert abs(_geo(u1, u2, u3, a, P) - _geo(u1, u2, u3, b, P)) < 1e-12
                np.testing.assert_allclose(wrap(a - b), 0.0, atol=1e-7)
            elif lock_distance(u1, u2, u3, b[1]) > 1e-3:
                np.testing.assert_allclose(wrap(a - b), 0.0, atol=1e-12)
            else:
                assert abs(wrap(a[1] - b[1])) < 1e-12
                assert np.abs(fk3(u1, u2, u3, a) - fk3(u1, u2, u3, b)).max() < 1e-12


def test_per_target_axes_partly_shared_broadcast():
    """Per-target w2 with shared w1, w3 (broadcast by the caller) against one joint each."""
    rng = np.random.default_rng(11)
    w1, w3 = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    w2 = np.array([np.cross(w3, w1) + 0.3 * rng.normal(size=3) for _ in range(70)])
    R = np.array([random_rotation(rng) for _ in range(70)])
    res = three_axis_ik(w1, w2, w3, R)
    for i in range(70):
        one = three_axis_ik(w1, w2[i], w3, np.broadcast_to(R[i], (64, 3, 3)))
        assert res.count[i] == one.count[0] and res.is_ls[i] == one.is_ls[0]
        np.testing.assert_allclose(res.angles[i], one.angles[0], atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("n", [5, 100])
@pytest.mark.parametrize(
    "which, bad, match",
    [
        (0, np.zeros(3), r"w1: zero-length axis \(norm <= 1e-12\) at index \(3,\)"),
        (1, np.array([0.0, 1e-13, 0.0]), r"w2: zero-length axis \(norm <= 1e-12\) at index \(3,\)"),
        (2, np.array([0.0, np.nan, 1.0]), "w3"),
        (1, np.array([0.0, 0.0, -2.0]), "w1, w2: axes are parallel"),
        (1, np.array([1.0, 0.0, 1e-11]), "w2, w3: axes are parallel"),
    ],
)
def test_bad_per_target_axes_raise_the_boundary_error(n, which, bad, match):
    """One bad joint among per-target axes raises what the NumPy validation raises."""
    W = np.tile(np.eye(3)[[2, 1, 0]], (n, 1, 1))  # Z, Y, X
    W[3, which] = bad
    R = np.tile(np.eye(3), (n, 1, 1))
    with pytest.raises(ValueError, match=match):
        three_axis_ik(W[:, 0], W[:, 1], W[:, 2], R)


def test_per_target_axes_report_bad_targets_as_before():
    W = np.tile(np.eye(3)[[2, 1, 0]], (100, 1, 1))
    R = np.tile(np.eye(3), (100, 1, 1))
    R[7, 0, 0] = -1.0
    with pytest.raises(ValueError, match=r"batch index \(7,\) has det <= 0"):
        three_axis_ik(W[:, 0], W[:, 1], W[:, 2], R)
    R[7, 0, 0] = np.inf
    with pytest.raises(ValueError, match="R"):
        three_axis_ik(W[:, 0], W[:, 1], W[:, 2], R)


def test_axes_at_the_check_margin_take_the_numpy_path():
    """Axes the kernel flags (within its margin) but the boundary accepts are still solved."""
    w1 = np.array([[0.0, 0.0, 1.0]] * 70)
    w1[5] = [0.0, 0.0, 1.0000001e-12]  # just above the zero-length threshold
    w2 = np.array([[0.0, 1.0, 0.0]] * 70)
    w3 = np.array([[1.0, 0.0, 0.0]] * 70)
    R = np.array([random_rotation(np.random.default_rng(i)) for i in range(70)])
    res = three_axis_ik(w1, w2, w3, R)
    ref = three_axis_ik(np.eye(3)[2], np.eye(3)[1], np.eye(3)[0], R)
    np.testing.assert_allclose(res.angles, ref.angles, atol=1e-12, equal_nan=True)


def test_per_target_precompute_matches_numpy_normalisation_bit_for_bit():
    """The per-target kernel's unit axes and axis quantities are those of the shared path
    (NumPy normalisation, then the shared precompute), bit for bit: no FMA is involved."""
    from vimocap._validate import check_unit_axes
    from vimocap.ik import _three_axis_kernel as _k

    rng = np.random.default_rng(2)
    m = _k.BLOCK
    W = rng.normal(size=(m, 3, 3)) * rng.uniform(0.2, 5, (m, 3, 1))
    S = np.empty(_k.N_SCRATCH * _k.BLOCK)
    _k._precompute_block(*(np.ascontiguousarray(W[:, k]).reshape(-1) for k in range(3)), 1e-24, 1e-18, S)
    S = S.reshape(_k.N_SCRATCH, _k.BLOCK)
    pre = np.empty(_k.N_PRE)
    for i in range(m):
        Wn = np.array([check_unit_axes(W[i, k], "w") for k in range(3)])
        _k._precompute(Wn, pre)
        np.testing.assert_array_equal(S[:9, i], Wn.reshape(9))
        np.testing.assert_array_equal(S[9 : 9 + _k.N_PRE, i], pre)
    assert not S[-1, :m].any()  # no axes flagged


def test_empty_batch_of_per_target_axes():
    res = three_axis_ik(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)))
    assert res.angles.shape == (0, 2, 3) and res.count.shape == (0,) and res.is_ls.shape == (0,)
