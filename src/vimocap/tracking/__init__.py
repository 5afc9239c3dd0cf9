"""Tracking: interacting simulated annealing on the IMU pose manifold with image cues.

- :mod:`vimocap.tracking.config`: the configuration tree (one set of defaults, a doc per field).
- :mod:`vimocap.tracking.tracker`: the per-frame :class:`Tracker` and its :class:`TrackerState`.
- :mod:`vimocap.tracking.energy_terms`: the energy's weighted terms; :func:`register_term` adds one.
- :mod:`vimocap.tracking.modes`: hybrid / video / imu as strategies, the particle layout.
- :mod:`vimocap.tracking.refinement`: the per-limb refinement.
- :mod:`vimocap.tracking.annealing`, :mod:`vimocap.tracking.twist_moves`, :mod:`vimocap.tracking.start`,
  :mod:`vimocap.tracking.init`, :mod:`vimocap.tracking.subject`: the annealing, the twist moves, the
  first pose, the keypoint fits, the subject fit.
"""

from vimocap.tracking.annealing import AnnealingConfig, AnnealingResult, anneal, beta_for_survival, systematic_resample
from vimocap.tracking.config import (ImuHandlingConfig, MotionPriorConfig, PosePriorConfig, RefinementConfig,
                                     TrackerConfig, TwistMotionConfig)
from vimocap.tracking.energy_terms import EnergyContext, EnergyTerm, register_term, registered_terms
from vimocap.tracking.modes import MODE_CLASSES, ParticleLayout, TrackingMode
from vimocap.tracking.refinement import LimbRefinement
from vimocap.tracking.tracker import MODES, FrameInput, Tracker, TrackerState, TrackResult, limb_groups
from vimocap.tracking.twist_moves import TwistJoint, twist_about_bone, twist_angles, twist_joints

__all__ = [
    "MODES",
    "MODE_CLASSES",
    "AnnealingConfig",
    "AnnealingResult",
    "EnergyContext",
    "EnergyTerm",
    "FrameInput",
    "ImuHandlingConfig",
    "LimbRefinement",
    "MotionPriorConfig",
    "ParticleLayout",
    "PosePriorConfig",
    "RefinementConfig",
    "TrackResult",
    "Tracker",
    "TrackerConfig",
    "TrackerState",
    "TrackingMode",
    "TwistJoint",
    "TwistMotionConfig",
    "anneal",
    "beta_for_survival",
    "limb_groups",
    "register_term",
    "registered_terms",
    "systematic_resample",
    "twist_about_bone",
    "twist_angles",
    "twist_joints",
]
