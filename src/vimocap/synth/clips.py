"""Motion clips for synthetic sessions: the built-in clips and user files.

Built-in clips (DeepMimic format, shipped in ``vimocap/data/motions/``, see
``vimocap/data/ATTRIBUTION.md``): ``walk``, ``run``, ``jump`` (looping, ``"Loop": "wrap"``),
``kick`` and ``punch`` (not looping). :func:`resolve_motion` accepts one of these names or a
path to a DeepMimic clip (``.txt``/``.json``) or a BVH file: one whose joints carry the model's joint
or segment names (e.g. written by :func:`vimocap.body.save_bvh`) is read as it is; any other human
BVH (CMU, Mixamo, Blender rigs, Y- or Z-up) is retargeted through the name map of
:mod:`vimocap.body.retarget`.

Convention: trajectories of the default humanoid (faces +x, Z up, metres, radians), times from 0.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from vimocap._validate import check_choice
from vimocap.body import BodyModel, PoseTrajectory, default_humanoid, load_bvh, load_deepmimic
from vimocap.body.bvh import read_bvh
from vimocap.body.retarget import UP_AXES, retarget_bvh

logger = logging.getLogger(__name__)

__all__ = ["BUILTIN_CLIPS", "Motion", "builtin_clip_names", "builtin_clip_path", "resolve_motion"]

#: Built-in clip name -> file in ``vimocap/data/motions/``.
BUILTIN_CLIPS: dict[str, str] = {
    "walk": "humanoid3d_walk.txt",
    "run": "humanoid3d_run.txt",
    "jump": "humanoid3d_jump.txt",
    "kick": "humanoid3d_kick.txt",
    "punch": "humanoid3d_punch.txt",
}


@dataclass(frozen=True)
class Motion:
    """A resolved motion: its trajectory, the model it is for, a short name and where it came from."""

    trajectory: PoseTrajectory
    model: BodyModel
    name: str
    source: str


def builtin_clip_names() -> tuple[str, ...]:
    return tuple(BUILTIN_CLIPS)


def builtin_clip_path(name: str) -> Path:
    """Path of a built-in clip file (ValueError for an unknown name)."""
    if name not in BUILTIN_CLIPS:
        raise ValueError(f"motion: unknown built-in clip {name!r}; built-in: {', '.join(BUILTIN_CLIPS)}")
    res = resources.files("vimocap").joinpath("data", "motions", BUILTIN_CLIPS[name])
    path = Path(str(res))
    if not path.is_file():
        raise ValueError(f"motion: built-in clip file {BUILTIN_CLIPS[name]!r} is missing from the package ({path})")
    return path


def _names_the_model(path: Path, model: BodyModel) -> bool:
    names = set(read_bvh(path).joint_names)
    return all(j in names or s in names for j, s in zip(model.joint_names, model.segment_names))


def resolve_motion(name_or_path: str | os.PathLike, model: BodyModel | None = None, *,
                   bvh_units_per_metre: float = 100.0, bvh_up: str = "auto") -> Motion:
    """The motion named by a built-in clip name or a file path.

    name_or_path: ``"walk"``, ``"run"``, ``"jump"``, ``"kick"``, ``"punch"``, or a path to a
    DeepMimic clip (JSON, any extension but ``.bvh``) or a ``.bvh`` file. model: the body model
    (default :func:`vimocap.body.default_humanoid`). A BVH file naming the model's joints is read
    with ``bvh_units_per_metre``; any other is retargeted (:func:`vimocap.body.retarget.retarget_bvh`,
    ``bvh_up``: ``"auto"``, ``"y"`` or ``"z"``; file units from the leg length).
    Raises ValueError naming the motion for unknown names, missing or malformed files, and BVH
    files that lack joints the model needs (named).
    """
    model = default_humanoid() if model is None else model
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_CLIPS:
        path = builtin_clip_path(name_or_path)
        traj = load_deepmimic(path, model)
        return Motion(traj, model, name_or_path, f"builtin:{name_or_path}")
    try:
        path = Path(os.fspath(name_or_path))
    except TypeError:
        raise ValueError(f"motion: expected a clip name or a file path, got {type(name_or_path).__name__}") from None
    if not path.is_file():
        hint = "" if path.suffix else f" (built-in clips: {', '.join(BUILTIN_CLIPS)})"
        raise ValueError(f"motion: {str(name_or_path)!r} is neither a built-in clip nor an existing file{hint}")
    check_choice(bvh_up, "bvh_up", UP_AXES)
    if path.suffix.lower() == ".bvh":
        try:
            if _names_the_model(path, model):
                traj, _ = load_bvh(path, model, units_per_metre=bvh_units_per_metre)
            else:
                logger.info("%s: joints not named like model %s: retargeted through the human BVH name map",
                            path, model.name)
                traj = retarget_bvh(read_bvh(path), model, up=bvh_up)
        except ValueError as exc:
            raise ValueError(f"motion: {path}: {exc}") from None
    else:
        traj = load_deepmimic(path, model)
    if traj.n_frames < 2:
        raise ValueError(f"motion: {path}: expected at least 2 frames, got {traj.n_frames}")
    logger.info("motion %s: %d frames, %.2f s, %s", path, traj.n_frames, traj.duration,
                "looping" if traj.loop else "not looping")
    return Motion(traj, model, path.stem, str(path))
