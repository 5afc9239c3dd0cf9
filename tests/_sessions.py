"""Synthetic sessions for the tests, synchronised with their true clocks (no audio sync run)."""

from __future__ import annotations

import tomllib
from pathlib import Path


def synced_synthetic_session(config, folder) -> Path:
    """``vimocap.synth.synthesize(config)`` into ``folder``, its ``[sync]`` set to the truth's clocks."""
    from vimocap.session.format import SyncResults
    from vimocap.session.io import update_sync
    from vimocap.synth import synthesize

    s = synthesize(config, folder, progress=False)
    truth = tomllib.loads(s.path(s.ground_truth.summary).read_text())
    update_sync(s.folder, SyncResults(reference=truth["reference_camera"], camera_offsets=truth["camera_offsets"],
                                      imu_offset=truth["imu_offset"], method="ground truth (test)"))
    return Path(s.folder)
