"""vimocap sync SESSION on a small synthetic session: camera and IMU offsets against the truth."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from vimocap.cli.main import main
from vimocap.session.io import load_session
from vimocap.synth import SynthConfig, synthesize
from vimocap.stages.sync import sync_session


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sync") / "s"
    synthesize(SynthConfig(body="capsules", motion="walk", duration=2.5, cameras=3, width=320, height=180, seed=3), out,
               progress=False)
    return out


def _truth(folder):
    with open(folder / "ground_truth" / "truth.toml", "rb") as f:
        return tomllib.load(f)


def test_session_sync_recovers_clock_offsets(session_dir):
    truth = _truth(session_dir)
    res = sync_session(session_dir, source_position=truth["sound_source_W"])
    for name, off in truth["camera_offsets"].items():
        assert abs(res.camera_offsets[name] - off) < 5e-5, name  # 0.05 ms, propagation removed
    assert abs(res.imu_offset - truth["imu_offset"]) < 1.0 / 100.0  # under one IMU sample
    stored = load_session(session_dir).sync
    assert stored is not None and stored.imu_offset == pytest.approx(res.imu_offset)
    assert dict(stored.camera_offsets) == pytest.approx(dict(res.camera_offsets))


def test_session_sync_without_source_gives_acoustic_offsets(session_dir):
    truth = _truth(session_dir)
    res = sync_session(session_dir, write=False)
    errs = [abs(res.camera_offsets[n] - o) for n, o in truth["camera_offsets"].items()]
    # the propagation delay differences stay in: milliseconds, not more than the rig allows (~6 m)
    assert max(errs) < 0.02
    assert max(errs) > 1e-5


def test_cli_shorthand_and_errors(session_dir, capsys):
    truth = _truth(session_dir)
    assert main(["sync", str(session_dir), "--source", *map(str, truth["sound_source_W"]), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"imu_offset"' in out
    assert main(["sync", str(session_dir / "missing")]) == 2
    with pytest.raises(ValueError, match="clap_sensors"):
        sync_session(session_dir, clap_sensors=["nope"], write=False)
    assert np.isfinite(load_session(session_dir).sync.imu_offset)


def test_clap_association_ignores_weak_onsets_that_line_up_with_a_punch():
    """A punch after the clap is seen by both forearms like a clap; a faint speech onset that
    happens to sit at (punch time - clap gap) must not make the punch the clap."""
    from vimocap.stages.sync import _associate

    audio = np.array([0.535, 1.142, 1.679, 3.67])
    strength = np.array([0.03, 1.0, 0.03, 0.05])
    imu = np.array([2.167, 2.741, 4.328])  # clap, punch, punch
    support = np.array([4.0, 4.0, 3.0])
    a, i = _associate(audio, strength, imu, support)
    assert list(a) == [1] and list(i) == [0]
