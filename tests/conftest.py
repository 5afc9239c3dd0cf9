"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

REPO = Path(__file__).resolve().parents[1]

# CI has 2 cores and a 90-minute budget for everything: keep property tests bounded and
# deterministic (derandomize) so a failure reproduces on every run.
settings.register_profile(
    "ci", max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("VIMOCAP_HYPOTHESIS_PROFILE", "ci"))


def _shared_data_dir() -> Path:
    env = os.environ.get("VIMOCAP_SHARED_DATA")
    if env:
        return Path(env)
    return REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real recordings in ../shared/data; tests using it skip where it is absent."""
    path = _shared_data_dir()
    if not (path / "README.md").exists():
        pytest.skip(f"real data folder not found at {path} (set VIMOCAP_SHARED_DATA); a fresh clone has none")
    return path


@pytest.fixture(scope="session")
def imu_session(tmp_path_factory):
    """A small synthetic session (4 cameras, 160 x 120, synchronised, IMUs with a heading in R_WI)
    without masks or keypoints: what ``vimocap detect`` starts from."""
    import sys
    from pathlib import Path

    from vimocap.session.io import update_cameras
    from vimocap.synth import SynthConfig

    sys.path.insert(0, str(Path(__file__).parent))
    from _sessions import synced_synthetic_session

    folder = synced_synthetic_session(SynthConfig(body="capsules", duration=2.0, cameras=4, width=160, height=120, seed=1,
                                                  keypoints=False), tmp_path_factory.mktemp("imusubj") / "s")
    import shutil

    shutil.rmtree(folder / "masks")
    update_cameras(folder, {f"cam{k}": {"masks": None} for k in range(4)})
    return folder
