"""numba kernel of the ball joints' rotations as quaternions (valid input assumed), for
:func:`vimocap.tracking.twist_moves.joint_quaternions` and the tracker's twist priors."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def joint_quaternions_kernel(x, dofs, axes, out):
    """out[p, j] = (w, x, y, z) of ``R_J = exp(th1 w1^) exp(th2 w2^) exp(th3 w3^)`` of joint j for
    poses x (P, D); dofs (J, 3) int, axes (J, 3, 3) rows: the Hamilton product of the three
    axis-angle quaternions."""
    P = x.shape[0]
    J = dofs.shape[0]
    for p in range(P):
        for j in range(J):
            w = 1.0
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
            for k in range(3):
                h = 0.5 * x[p, dofs[j, k]]
                c = math.cos(h)
                s = math.sin(h)
                a0 = s * axes[j, k, 0]
                a1 = s * axes[j, k, 1]
                a2 = s * axes[j, k, 2]
                nw = w * c - (v0 * a0 + v1 * a1 + v2 * a2)
                n0 = w * a0 + c * v0 + (v1 * a2 - v2 * a1)
                n1 = w * a1 + c * v1 + (v2 * a0 - v0 * a2)
                n2 = w * a2 + c * v2 + (v0 * a1 - v1 * a0)
                w, v0, v1, v2 = nw, n0, n1, n2
            out[p, j, 0] = w
            out[p, j, 1] = v0
            out[p, j, 2] = v1
            out[p, j, 3] = v2
    return out
