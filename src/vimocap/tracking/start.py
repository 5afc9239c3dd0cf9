"""The first pose of a track: a keypoint fit settled on the images (:func:`settle`), or, without
keypoints, a coarse search (:func:`initial_pose`; docs/design.md §6.7).

The search:

1. Where: the silhouettes' centroids, back-projected from every camera, meet (least squares)
   near the body's centre; the root goes above that point with the feet on the floor (z = 0).
2. How it stands: with IMUs (hybrid, imu), the sensor orientations give the root orientation and
   the instrumented limbs by the closed-form IK (:func:`vimocap.manifold.reconstruct`); video
   alone tries headings every 30 degrees of the rest pose and keeps the lowest image energy.
3. A few annealing passes on the first frame: the first half with twice the particles and
   layers and a wide spread (0.4 rad per joint), then the tracker's own; then each arm searched
   on its own over a coarse grid (shoulder swing x elbow bend, :func:`limb_grid`) and, where that
   finds a clearly better arm, the passes again, kept if the whole pose then fits better.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from vimocap._validate import as_rng, check_int
from vimocap.body.fk import joint_positions
from vimocap.body.model import BodyModel
from vimocap.tracking.tracker import FrameInput, Tracker
from vimocap.vision.energy import FrameObservation

log = logging.getLogger(__name__)

__all__ = ["silhouette_centre", "on_floor", "initial_pose", "limb_grid", "settle"]


def silhouette_centre(cameras, obs: FrameObservation) -> np.ndarray:
    """(3,) world point nearest (least squares) to the rays through each mask's centroid, m.
    Cameras whose mask is empty are skipped; fewer than two views raise ValueError."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    used = 0
    for cam, m in zip(cameras, obs.masks):
        v, u = np.nonzero(m)
        if u.size < 4:
            continue
        d = cam.rays_W(np.array([u.mean(), v.mean()]))
        d = d / np.linalg.norm(d)
        P = np.eye(3) - np.outer(d, d)
        c = cam.center_W
        A += P
        b += P @ c
        used += 1
    if used < 2:
        raise ValueError(f"obs.masks: the subject is seen in {used} camera(s) of the first frame; need 2 to place it")
    return np.linalg.solve(A, b)


def on_floor(model: BodyModel, pose: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
    """The pose (D,) or poses (..., D) moved vertically so that the lowest joint or site of each
    is at ``floor_z``."""
    x = np.array(pose, dtype=np.float64)
    z = joint_positions(model, x)[..., 2].min(axis=-1)
    x[..., 2] += floor_z - z
    return x


def _limb_grids(tracker: Tracker) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per active ball joint with an active hinge child (shoulder + elbow): the DoF indices
    (two non-twist axes, the hinge) and a grid of their values, (G, 3) radians."""
    from vimocap.tracking.tracker import twist_dofs

    model = tracker.model
    active = set(tracker.active.tolist())
    twist = set(twist_dofs(model).tolist())
    out = []
    for j in model.joints[1:]:
        if j.rotation_dofs.size != 3 or not set(j.rotation_dofs.tolist()) <= active:
            continue
        hinges = [c for c in model.joints if c.parent_segment == j.segment and c.rotation_dofs.size == 1
                  and int(c.rotation_dofs[0]) in active]
        swing = [int(d) for d in j.rotation_dofs if int(d) not in twist]
        if not hinges or len(swing) != 2:
            continue
        dofs = np.array(swing + [int(hinges[0].rotation_dofs[0])])
        a = np.linspace(-2.4, 2.4, 7)
        grid = np.array(np.meshgrid(a, a, [0.0, 0.8, 1.6], indexing="ij")).reshape(3, -1).T
        lo, hi = model.lower[dofs], model.upper[dofs]
        out.append((dofs, np.clip(grid, np.where(np.isfinite(lo), lo, -np.inf), np.where(np.isfinite(hi), hi, np.inf))))
    return out


def limb_grid(tracker: Tracker, x: np.ndarray, obs: FrameObservation, passes: int = 2,
              margin: float = 0.01) -> np.ndarray:
    """Coarse search of each limb on its own (shoulder swing x elbow, 147 candidates per arm, the
    rest of the pose fixed), kept where it lowers the image energy by more than ``margin``: raised
    or stretched arms are beyond the reach of the annealing's diffusion from the rest pose, while
    arms near the rest pose only trade small energy differences the coarse grid cannot judge."""
    x = np.array(x, dtype=np.float64)
    grids = _limb_grids(tracker)
    if not grids:
        return x
    e0 = float(tracker.energy(obs, x[None])[0])
    for _ in range(passes):
        for dofs, grid in grids:
            cands = np.broadcast_to(x, (grid.shape[0] + 1, x.size)).copy()
            cands[1:, dofs] = grid
            E = tracker.energy(obs, cands)
            k = int(np.argmin(E))
            if E[k] < e0 - margin:
                x, e0 = cands[k], float(E[k])
    return x


def settle(tracker: Tracker, frame: FrameInput, x: np.ndarray, rng, steps: int = 4) -> tuple[np.ndarray, float]:
    """``steps`` (>= 1) annealing steps of ``tracker`` on ``frame`` from a start ``x`` (D,) that
    is already near the pose (a keypoint fit), without the motion priors (there is no previous
    frame), each from the best so far; returns ``(pose, energy)`` of the step with the lowest
    energy (a step's estimate is its particles' weighted mean, which may fit worse than the one
    before). The start itself is not a candidate: in the modes with IMUs it is not on their
    manifold until a step has projected it."""
    check_int(steps, "steps", 1)
    if frame.obs is None:
        raise ValueError("frame: settling the first pose needs image observations")
    rng = as_rng(rng)
    with tracker.without_motion_prior():
        best, e_best = tracker.step(np.array(x, dtype=np.float64), frame, rng)
        for _ in range(int(steps) - 1):
            xs, es = tracker.step(best, frame, rng)
            if es < e_best:
                best, e_best = xs, es
    return best, float(e_best)


def initial_pose(tracker: Tracker, frame: FrameInput, rng, *, refine: int = 4, headings: int = 12,
                 arm_grid: bool = True, search_rounds: int = 3, restarts: int = 1) -> np.ndarray:
    """A first pose for ``tracker`` on ``frame`` (see the module docstring); (D,). arm_grid: try
    :func:`limb_grid` after the passes. search_rounds: at most this many rounds of the uniform
    limb search (:meth:`Tracker.search_limbs`, with a tracker that refines limbs) and whole-pose
    steps. restarts: the whole search made this many times, the first with ``rng`` itself (so
    ``restarts=1`` is one search), the others with streams seeded from it; the lowest image
    energy is kept (the search is stochastic: two searches of the same frame can end in different
    minima, one of them with an arm behind the body)."""
    check_int(restarts, "restarts", 1)
    rng = as_rng(rng)
    # no previous frame: the motion priors would pull towards the search's own start poses
    with tracker.without_motion_prior():
        best, e_best = _search_once(tracker, frame, rng, refine, headings, arm_grid, search_rounds)
        for k in range(1, int(restarts)):
            x, e = _search_once(tracker, frame, np.random.default_rng(rng.integers(2**63)), refine, headings, arm_grid,
                                search_rounds)
            log.info("initial pose: restart %d ends at energy %.4f (best so far %.4f)", k, e, e_best)
            if e < e_best:
                best, e_best = x, e
    return best


def _search_once(tracker: Tracker, frame: FrameInput, rng, refine: int, headings: int, arm_grid: bool,
                 search_rounds: int) -> tuple[np.ndarray, float]:
    model = tracker.model
    if frame.obs is None:
        raise ValueError("frame: the coarse search needs image observations")
    centre = silhouette_centre(tracker.cameras, frame.obs)
    x = model.zero_pose()
    x[0], x[1] = centre[0], centre[1]
    x = on_floor(model, x)
    cfg = tracker.config
    wide = Tracker(model, tracker.cameras, dataclasses.replace(
        cfg, motion=dataclasses.replace(cfg.motion, std_joint=0.4, std_root=0.15, std_translation=0.05, weight=0.0),
        twist_motion=dataclasses.replace(cfg.twist_motion, weight=0.0),
        annealing=dataclasses.replace(cfg.annealing, particles=2 * cfg.annealing.particles,
                                      layers=2 * cfg.annealing.layers)), split=tracker.split, R_WI=tracker.R_WI)

    def passes(x0):
        # a wide search first: the rest pose's arms and trunk may be far from the first frame's
        e = float("nan")
        for k in range(refine):
            x0, e = (wide if k < refine // 2 else tracker).step(x0, frame, rng)
        return x0, e

    def refined(x0):
        x1, e1 = passes(x0)
        if not arm_grid:
            return x1, e1
        # arms the annealing did not reach (raised, stretched): a coarse grid per arm, refined again
        # and kept only if the whole pose then fits better
        x2 = limb_grid(tracker, x1, frame.obs)
        if np.array_equal(x2, x1):
            return x1, e1
        x2, e2 = passes(x2)
        return (x2, e2) if e2 < e1 else (x1, e1)

    if tracker.mode.needs_imus:
        from vimocap.manifold.reconstruct import reconstruct

        assert tracker.split is not None  # Tracker requires one in these modes
        res = reconstruct(tracker.split, x[None], frame.R_IS, R_WI=tracker.R_WI)
        x, e = refined(on_floor(model, res.poses[0]))
    else:
        h_dof = model.joints[0].rotation_dofs[0]
        cands = []
        for h in np.linspace(-np.pi, np.pi, headings, endpoint=False):
            c = x.copy()
            c[h_dof] = h
            cands.append(c)
        E = tracker.energy(frame.obs, np.array(cands))
        best = cands[int(np.argmin(E))]
        # a silhouette hardly tells front from back: refine both and keep the better
        flipped = best.copy()
        flipped[h_dof] = np.angle(np.exp(1j * (best[h_dof] + np.pi)))
        (xa, ea), (xb, eb) = refined(best), refined(flipped)
        x, e = (xa, ea) if ea <= eb else (xb, eb)
        log.info("initial heading %.0f deg (energies after refinement %.4f / %.4f for the flipped heading)",
                 np.rad2deg(x[h_dof]), ea, eb)
    if tracker.limb_groups:
        # each limb from anywhere within its limits (what the passes and the grid missed: raised,
        # crossed arms), then whole-pose steps, alternated while the energy still falls by 2%:
        # a wrong chest hides the right arm and the other way round
        for _ in range(search_rounds):
            x1, e1 = tracker.search_limbs(x, frame, rng, particles=1000, layers=10)
            for _ in range(3):
                xs, es = tracker.step(x1, frame, rng)
                if es < e1:
                    x1, e1 = xs, es
            if not e1 < e:
                break
            improved = e1 < 0.98 * e
            x, e = x1, e1
            if not improved:
                break
    log.info("initial pose: root at %s, energy %.4f", np.round(x[:3], 3).tolist(), e)
    return x, e
