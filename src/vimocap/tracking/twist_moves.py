"""Twist moves: rotate a ball joint's segment about its own bone, keeping the bone's direction.

A straight arm's twist about its bone is invisible in silhouettes, so the annealing's local
diffusion lets it wander; when the elbow bends again, the forearm shows the twist, but the
estimate may sit 90-180 degrees away from it, a distance no local move crosses. A twist move
proposes that jump directly: for a ball joint ``R_J = exp(th1 w1^) exp(th2 w2^) exp(th3 w3^)``
(zero-pose world axes) with bone direction ``b`` (world, zero pose),

    R_J' = R_J exp(phi b^)      (so R_J' b = R_J b: the child joint does not move)

and the new angles are the closed-form three-axis IK of ``R_J'`` (:func:`vimocap.ik.three_axis_ik`),
the solution within the joint limits closest to the old angles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vimocap.body.fk import joint_positions
from vimocap.body.model import BodyModel
from vimocap.geometry.quaternions import _qmul
from vimocap.geometry.rotations import exp_so3
from vimocap.ik.three_axis import three_axis_ik

__all__ = ["TwistJoint", "bone_axes", "hold_children", "joint_rotation", "set_joint_rotation", "twist_angles",
           "joint_quaternions", "pack_twist_joints", "twist_from_quaternions", "twist_steps",
           "twist_joints", "twist_about_bone", "wrap_angle"]


class TwistJoint(NamedTuple):
    """A ball joint with a bone: its three DoF indices (3,), their axes (3, 3) (rows, zero-pose
    world frame), the unit bone direction (3,) (zero-pose world frame) and the joint's name."""

    dofs: np.ndarray
    axes: np.ndarray
    bone: np.ndarray
    name: str = ""


def bone_axes(model: BodyModel) -> dict[int, np.ndarray]:
    """Unit bone direction at the zero pose (world frame) of every joint whose segment has child
    joints (the mean direction to them) or, failing those, sites; keyed by joint index."""
    x0 = model.zero_pose()
    P = joint_positions(model, x0)
    n_joints = model.n_segments
    out = {}
    for k, j in enumerate(model.joints):
        kids = [i for i, jj in enumerate(model.joints) if jj.parent_segment == j.segment]
        ends = [P[i] for i in kids] or [P[n_joints + i] for i, st in enumerate(model.sites)
                                        if model.segment_index(st.segment) == j.segment]
        if not ends:
            continue
        bone = np.mean(ends, axis=0) - P[j.segment]
        if np.linalg.norm(bone) > 1e-9:
            out[k] = bone / np.linalg.norm(bone)
    return out


def twist_joints(model: BodyModel, dofs=None) -> list[TwistJoint]:
    """The 3-DoF rotational joints with a bone (:func:`bone_axes`), each as a :class:`TwistJoint`;
    with ``dofs`` given, only the joints all of whose rotation DoFs are among them."""
    keep = None if dofs is None else {int(d) for d in np.asarray(dofs).reshape(-1)}
    out = []
    for k, bone in bone_axes(model).items():
        j = model.joints[k]
        if k == 0 or j.rotation_dofs.size != 3:
            continue
        if keep is not None and not set(j.rotation_dofs.tolist()) <= keep:
            continue
        axes = np.stack([model.dof_axis[d] for d in j.rotation_dofs])
        out.append(TwistJoint(np.asarray(j.rotation_dofs, dtype=np.int64), axes, bone, j.name))
    return out


def wrap_angle(a):
    """Angles (radians) wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def joint_rotation(poses, joint: TwistJoint) -> np.ndarray:
    """(N, 3, 3) ``R_J = exp(th1 w1^) exp(th2 w2^) exp(th3 w3^)`` of ``joint`` (zero-pose world axes)."""
    th = np.asarray(poses, dtype=np.float64)[:, joint.dofs]
    w1, w2, w3 = joint.axes
    return exp_so3(th[:, :1] * w1) @ exp_so3(th[:, 1:2] * w2) @ exp_so3(th[:, 2:3] * w3)


def set_joint_rotation(poses, joint: TwistJoint, R, lower=None, upper=None) -> tuple[np.ndarray, np.ndarray]:
    """Poses (N, D) with ``joint``'s angles set so that its rotation is ``R`` (N, 3, 3), by the
    closed-form three-axis IK; of its solutions the one within ``lower``/``upper`` (D,) (when
    given) nearest the old angles. Returns (poses, done (N,) bool); where no solution lies within
    the limits the pose keeps its old angles and ``done`` is False."""
    x = np.array(poses, dtype=np.float64, copy=True)
    th = x[:, joint.dofs]
    w1, w2, w3 = joint.axes
    ang = three_axis_ik(w1, w2, w3, R).angles  # (N, 2, 3), NaN past count
    # angles equal modulo 2 pi: take the representative nearest the old angles
    ang = th[:, None, :] + wrap_angle(ang - th[:, None, :])
    cost = np.where(np.isfinite(ang).all(axis=-1), np.abs(ang - th[:, None, :]).sum(axis=-1), np.inf)
    if lower is not None and upper is not None:
        lo = np.asarray(lower, dtype=np.float64)[joint.dofs]
        hi = np.asarray(upper, dtype=np.float64)[joint.dofs]
        for shift in (-2.0 * np.pi, 2.0 * np.pi):  # per angle, a representative inside its limits
            alt = ang + shift
            better = (alt >= lo) & (alt <= hi) & ~((ang >= lo) & (ang <= hi))
            ang = np.where(better, alt, ang)
        cost = np.where(((ang >= lo) & (ang <= hi)).all(axis=-1), cost, np.inf)
    pick = np.argmin(cost, axis=1)
    done = np.isfinite(cost[np.arange(x.shape[0]), pick])
    rows = np.flatnonzero(done)
    x[np.ix_(rows, joint.dofs)] = ang[rows, pick[rows]]
    return x, done


def twist_about_bone(poses, joint: TwistJoint, phi, lower=None, upper=None) -> np.ndarray:
    """Poses (N, D) with ``joint`` turned by ``phi`` (N,) radians about its bone (module
    docstring); the other DoFs unchanged. Of the IK solutions, the one within ``lower``/``upper``
    (D,) limits (when given) nearest the old angles; where none is within them, the pose is left
    as it was (a clipped solution would move the bone). Convention: positive ``phi`` turns the
    segment counter-clockwise looking down the bone from its tip (right-hand rule about ``b``)."""
    x = np.asarray(poses, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"poses: expected shape (N, D), got {x.shape}")
    phi = np.broadcast_to(np.asarray(phi, dtype=np.float64), x.shape[:1])
    R_new = joint_rotation(x, joint) @ exp_so3(phi[:, None] * joint.bone)
    return set_joint_rotation(x, joint, R_new, lower, upper)[0]


def hold_children(poses, parent: TwistJoint, children, reference: np.ndarray, lower=None, upper=None):
    """Poses (N, D) whose ``parent`` joint differs from ``reference`` (D,), with each of
    ``children`` (ball joints whose parent segment is ``parent``'s, nothing between them) set so
    that ``R_parent R_child`` is the reference's: the child segments keep their world orientation
    (with the rest of the chain held) while the parent turns under them, e.g. the arms' directions
    while the chest turns. Returns (poses, done (N,) bool: every child within its limits)."""
    x = np.array(poses, dtype=np.float64, copy=True)
    ref = np.asarray(reference, dtype=np.float64)[None]
    Rp = joint_rotation(x, parent)
    A = joint_rotation(ref, parent)
    done = np.ones(x.shape[0], dtype=bool)
    for ch in children:
        target = np.swapaxes(Rp, -1, -2) @ (A @ joint_rotation(ref, ch))
        x, ok = set_joint_rotation(x, ch, target, lower, upper)
        done &= ok
    return x, done


def twist_angles(poses, joint: TwistJoint) -> np.ndarray:
    """(N,) twist of ``joint`` about its bone, radians in [-pi, pi): the twist part of the
    swing-twist split ``R_J = R_swing R_twist`` of its rotation, ``R_twist`` about the rest bone
    ``b``, read off the quaternion ``q`` of ``R_J`` as ``2 atan2(q_xyz . b, q_w)``. Unlike an
    Euler angle it measures the turn about the bone whatever the swing: a raised arm turned half
    round reads pi.

    The quaternion comes from the three axis-angle factors multiplied directly (Hamilton product,
    ``(w, x, y, z)``), no matrices."""
    x = np.asarray(poses, dtype=np.float64)
    th = x[..., joint.dofs]
    h = 0.5 * th
    c, s = np.cos(h), np.sin(h)
    q = np.concatenate([c[..., :1], s[..., :1] * joint.axes[0]], axis=-1)
    for k in (1, 2):
        w2, v2 = c[..., k:k + 1], s[..., k:k + 1] * joint.axes[k]
        w1, v1 = q[..., :1], q[..., 1:]
        q = np.concatenate([w1 * w2 - np.sum(v1 * v2, axis=-1, keepdims=True),
                            w1 * v2 + w2 * v1 + np.cross(v1, v2)], axis=-1)
    return wrap_angle(2.0 * np.arctan2(q[..., 1:] @ joint.bone, q[..., 0]))


def pack_twist_joints(joints) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``joints`` (a sequence of :class:`TwistJoint`) as arrays for the numba kernel: DoF indices
    (J, 3) int, axes (J, 3, 3) and bones (J, 3); built once where the same joints are used often."""
    joints = list(joints)
    return (np.array([j.dofs for j in joints], dtype=np.int64).reshape(-1, 3),
            np.ascontiguousarray(np.array([j.axes for j in joints], dtype=np.float64).reshape(-1, 3, 3)),
            np.ascontiguousarray(np.array([j.bone for j in joints], dtype=np.float64).reshape(-1, 3)))


def joint_quaternions(poses, joints, packed=None) -> np.ndarray:
    """(N, J, 4) quaternions (w, x, y, z) of the rotations ``R_J`` of ``joints`` for poses (N, D)
    (:func:`joint_rotation`), one numba pass; ``packed``: :func:`pack_twist_joints` of ``joints``
    where already built."""
    from vimocap.tracking._twist_kernel import joint_quaternions_kernel

    x = np.ascontiguousarray(np.atleast_2d(poses), dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"poses: expected shape (N, D), got {np.shape(poses)}")
    dofs, axes, _ = pack_twist_joints(joints) if packed is None else packed
    out = np.empty((x.shape[0], dofs.shape[0], 4))
    if not dofs.size:
        return out
    if dofs.max() >= x.shape[1]:
        raise ValueError(f"poses: {x.shape[1]} DoFs, but the joints use DoF {int(dofs.max())}")
    return joint_quaternions_kernel(x, dofs, axes, out)


def twist_from_quaternions(q, bones) -> np.ndarray:
    """(..., J) twist about ``bones`` (J, 3) of rotations ``q`` (..., J, 4) (w, x, y, z):
    ``2 atan2(q_xyz . b, q_w)`` wrapped to [-pi, pi), as :func:`twist_angles`."""
    return wrap_angle(2.0 * np.arctan2(np.einsum("...jk,jk->...j", q[..., 1:], bones), q[..., 0]))


def twist_steps(q, q_ref, bones) -> np.ndarray:
    """(..., J) turn about the bone from reference rotations ``q_ref`` (J, 4) to ``q`` (..., J, 4):
    the twist about ``b`` of ``conj(q_ref) q`` (``R_J = R_J,ref D``, ``D`` in the frame where the
    bone is ``b``). Unlike a difference of :func:`twist_angles`, it stays defined for a swing
    near a half turn (an arm raised overhead from a hanging rest), where the swing-twist split
    of ``R_J`` itself is singular."""
    return twist_from_quaternions(_qmul(q_ref * np.array([1.0, -1.0, -1.0, -1.0]), q), bones)
