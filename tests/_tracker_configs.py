"""Tracker configurations for the unit tests: the bare annealing a test is about, without the
priors, refinement and offset learning that the configuration tree turns on by default."""

from __future__ import annotations

import dataclasses

import numpy as np

from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import (ImuHandlingConfig, PosePriorConfig, RefinementConfig, TrackerConfig,
                                     TwistMotionConfig)
from vimocap.vision.energy import EnergyWeights

#: no pose or twist-motion prior, no per-limb refinement, no learnt offsets; 200 x 8 particles; the
#: capsule shape, since the tests' images are drawn from the capsule model itself
BARE = TrackerConfig(shape="capsules", annealing=AnnealingConfig(particles=200, layers=8), energy=EnergyWeights(keypoint_tau=10.0),
                     pose_prior=PosePriorConfig(weight=0.0, std=0.5, centres_deg={}),
                     twist_motion=TwistMotionConfig(weight=0.0, std_deg={}), refine=RefinementConfig(particles=0),
                     imu=ImuHandlingConfig(offset_rate=0.0))


def bare(**changes) -> TrackerConfig:
    """:data:`BARE` with ``changes``: top-level fields as values, a branch as a dict of its fields
    (``bare(mode="video", refine={"particles": 10})``)."""
    out = {}
    for name, v in changes.items():
        out[name] = dataclasses.replace(getattr(BARE, name), **v) if isinstance(v, dict) else v
    return dataclasses.replace(BARE, **out)


def deg_map(pairs) -> dict:
    """{joint: degrees} of (joint, radians) pairs."""
    return {str(n): float(np.rad2deg(v)) for n, v in pairs}
