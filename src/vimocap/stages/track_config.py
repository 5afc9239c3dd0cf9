"""The session's tracking configuration: the tree of :mod:`vimocap.tracking.config` (``tracker``)
beside the session-level options (how the session is read, the first pose, the subject, passes,
seed and checkpoints), one set of defaults with a one-line doc per field (docs/design.md §6.10).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from vimocap._validate import check_choice, check_int
from vimocap.session.inputs import InputConfig
from vimocap.tracking.config import TrackerConfig, documented, from_table, to_table

__all__ = ["TrackConfig", "FirstPoseConfig", "config_from_table", "INIT_METHODS", "SUBJECT_METHODS"]

#: First-pose methods of :class:`TrackConfig` and subject methods.
INIT_METHODS = ("auto", "search", "keypoints", "truth")
SUBJECT_METHODS = ("auto", "session", "keypoints")


@dataclass(frozen=True)
class FirstPoseConfig:
    """How the first frame's pose is found (and, with ``passes = 2``, the last frame's)."""

    method: str = documented("auto", "search (a coarse search of the images), keypoints (the least-squares fit to "
                                     "the triangulated keypoints, then `refine` tracker steps), truth (a synthetic "
                                     "session's true pose) or auto (keypoints where every camera has 2D keypoints, "
                                     "else search; search also where a frame's keypoints cannot be fitted)")
    refine: int = documented(4, "annealing passes on the first frame after the search, or tracker steps after the "
                                "keypoint fit (the lowest energy kept; 0: the fit as it is)")
    restarts: int = documented(2, "the search made this many times (independent random numbers), the best kept")

    def __post_init__(self) -> None:
        check_choice(self.method, "first_pose.method", INIT_METHODS)
        check_int(self.refine, "first_pose.refine", 0)
        check_int(self.restarts, "first_pose.restarts", 1)


@dataclass(frozen=True)
class TrackConfig:
    """A session's tracking: the tracker's tree (:class:`~vimocap.tracking.config.TrackerConfig`)
    and the session-level options. Saved whole in every RESULT's ``[config]``; the same table given
    back (``vimocap track --config``) repeats the run bit for bit."""

    tracker: TrackerConfig = documented(doc="per-frame tracking", factory=TrackerConfig)
    inputs: InputConfig = documented(doc="how the session is read", factory=InputConfig)
    first_pose: FirstPoseConfig = documented(doc="the first pose", factory=FirstPoseConfig)
    subject: str = documented("auto", "the body model: session (its model file, else the default humanoid at "
                                      "[subject] height), keypoints (size, trunk and capsule radii fitted to the "
                                      "first frames) or auto (keypoints where the session names no model file and "
                                      "every camera has keypoints)")
    shape_space_exclude: tuple[str, ...] = documented((), "persons of the body shape space left out of the subject's "
                                                          "surface fit (shape mesh; e.g. a benchmark's rendered "
                                                          "person, so that its own shape is not on offer)")
    seed: int = documented(0, "random seed")
    checkpoint_every: int = documented(25, "frames between checkpoints (0: none)")
    passes: int = documented(1, "1: forward in time (the paper's filter); 2: offline, also backward from a search "
                                "of the last frame, each frame the mean of the two passes (twice the time)")

    def __post_init__(self) -> None:
        for name, cls in (("tracker", TrackerConfig), ("inputs", InputConfig), ("first_pose", FirstPoseConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: expected a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        check_int(self.seed, "seed", 0)
        check_int(self.checkpoint_every, "checkpoint_every", 0)
        if isinstance(self.passes, bool) or self.passes not in (1, 2):
            raise ValueError(f"passes: expected 1 (forward) or 2 (forward and backward), got {self.passes!r}")
        check_choice(self.subject, "subject", SUBJECT_METHODS)
        ex = tuple(self.shape_space_exclude)
        if not all(isinstance(n, str) for n in ex):
            raise ValueError(f"shape_space_exclude: expected person names, got {self.shape_space_exclude!r}")
        object.__setattr__(self, "shape_space_exclude", ex)

    @property
    def mode(self) -> str:
        return self.tracker.mode

    def with_mode(self, mode: str) -> TrackConfig:
        """The same configuration in another mode."""
        return dataclasses.replace(self, tracker=dataclasses.replace(self.tracker, mode=mode))

    def as_table(self) -> dict:
        """The whole tree as a TOML-ready table (what a RESULT records)."""
        return to_table(self)


def config_from_table(table: dict, base: TrackConfig | None = None) -> TrackConfig:
    """A :class:`TrackConfig` from a (partial) table, the rest from ``base`` (the defaults where
    None); ValueError naming the dotted path of an unknown key or a bad value."""
    return from_table(TrackConfig, table, base=base)
