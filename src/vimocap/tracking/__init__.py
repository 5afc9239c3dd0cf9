"""Tracking: interacting simulated annealing on the IMU pose manifold with image cues."""

from vimocap.tracking.annealing import AnnealingConfig, AnnealingResult, anneal, beta_for_survival, systematic_resample
from vimocap.tracking.tracker import MODES, FrameInput, Tracker, TrackerConfig, TrackResult, limb_groups
from vimocap.tracking.twist_moves import TwistJoint, twist_about_bone, twist_angles, twist_joints

__all__ = [
    "MODES",
    "AnnealingConfig",
    "AnnealingResult",
    "FrameInput",
    "TrackResult",
    "Tracker",
    "TrackerConfig",
    "TwistJoint",
    "anneal",
    "beta_for_survival",
    "limb_groups",
    "systematic_resample",
    "twist_about_bone",
    "twist_angles",
    "twist_joints",
]
