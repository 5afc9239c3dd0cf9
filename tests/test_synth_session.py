"""A generated synthetic session: what was written matches the ground truth, and it is deterministic."""

from __future__ import annotations

import argparse
import filecmp
import glob
import tomllib
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from vimocap.cli import synth as synth_cli
from vimocap.geometry import geodesic_angle, quat_to_matrix
from vimocap.io import read_opensense_sto, read_xsens_txt
from vimocap.sensors import ImuPlacement, virtual_orientations
from vimocap.session import load_cameras, load_session, load_subject_model
from vimocap.synth import SynthConfig, synthesize

# small and short: 2 cameras at 320x180, 25 fps, 2.4 s of action, recordings starting <= 0.6 s early
CFG = SynthConfig(body="capsules", duration=2.4, cameras=2, width=320, height=180, fps=25.0, max_offset=0.6, max_tail=0.2, seed=7)


def _decode(path: Path):
    with av.open(str(path)) as c:
        frames = [(f.time, f.to_ndarray(format="rgb24")) for f in c.decode(video=0)]
    with av.open(str(path)) as c:
        chunks = [(f.time, f.sample_rate, f.to_ndarray().mean(axis=0)) for f in c.decode(audio=0)]
    audio = np.concatenate([a for _, _, a in chunks])
    return frames, chunks[0][0], chunks[0][1], audio


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "session"
    timings: dict = {}
    s = synthesize(CFG, out, progress=False, timings=timings)
    return s, timings


@pytest.fixture(scope="module")
def truth(made):
    s, _ = made
    gt = np.load(s.path(s.ground_truth.arrays))
    summary = tomllib.loads(s.path(s.ground_truth.summary).read_text())
    return gt, summary


def test_session_loads_and_is_complete(made, truth):
    s, timings = made
    again = load_session(s.folder)
    assert again == s
    assert s.camera_names == ("cam0", "cam1") and len(s.imus) == 10
    assert [i.name for i in s.imus_with_role("tracking")] == ["pelvis", "r_shank", "l_shank", "r_forearm", "l_forearm"]
    assert s.rates.imu_hz == 100.0 and s.rates.audio_hz == 48000.0
    assert s.sync is None and s.calibration is None  # offsets and R_WI are unknown to the session
    _gt, summary = truth
    assert summary["reference_camera"] == "cam0" and summary["camera_offsets"]["cam0"] == 0.0
    assert 20 <= abs(summary["R_WI_heading_deg"]) <= 60
    assert set(timings) >= {"motion", "render_encode", "total"}
    assert not [p for p in s.folder.parent.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_joints_fall_inside_the_masks(made, truth):
    s, _ = made
    gt, _ = truth
    model = load_subject_model(s)
    seg, p0, p1, _ = model.capsule_arrays()
    for cam in load_cameras(s):
        masks = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in sorted(glob.glob(str(s.path(s.camera(cam.name).masks) / "*.png")))]
        assert len(masks) == summary_frames(truth, cam.name)
        J = gt[f"joints_{cam.name}"][:, :model.n_segments]  # joint centres
        uv, ok = cam.project_with_mask(J)
        inside = ok & cam.in_image(uv, 2)
        hits = total = 0
        for n, m in enumerate(masks):
            assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 255}
            # the model's joint centres sit on capsule ends (up to 1 cm outside): allow one pixel
            md = cv2.dilate(m, np.ones((3, 3), np.uint8))
            for j in np.flatnonzero(inside[n]):
                u, v = np.round(uv[n, j]).astype(int)
                total += 1
                hits += md[v, u] > 0
        assert total > 10 * len(masks) and hits / total > 0.95
        # capsule mid-points are strictly inside
        from vimocap.body import forward_kinematics

        R, p = forward_kinematics(model, gt[f"poses_{cam.name}"])
        mid = p[:, seg] + np.einsum("nkij,kj->nki", R[:, seg], 0.5 * (p0 + p1))
        uv, ok = cam.project_with_mask(mid)
        inside = ok & cam.in_image(uv, 1)
        vals = [masks[n][int(round(uv[n, k, 1])), int(round(uv[n, k, 0]))] for n, k in zip(*np.nonzero(inside))]
        assert np.mean(np.array(vals) > 0) > 0.99


def summary_frames(truth, cam: str) -> int:
    return int(truth[1]["frames"][cam])


def test_videos_and_audio(made, truth):
    s, _ = made
    gt, _summary = truth
    for k, name in enumerate(s.camera_names):
        frames, a_t0, rate, audio = _decode(s.path(s.camera(name).video))
        n = summary_frames(truth, name)
        assert len(frames) == n
        times = np.array([t for t, _ in frames])
        np.testing.assert_allclose(times, np.arange(n) / 25.0, atol=1e-6)
        assert frames[0][1].shape == (180, 320, 3)
        np.testing.assert_allclose(gt[f"frame_times_{name}"], np.arange(n) / 25.0 + gt["camera_offsets"][k], atol=1e-9)
        assert rate == 48000 and abs(a_t0) < 1e-9
        expected = round(n / 25.0 * 48000)
        assert expected <= len(audio) < expected + 1024  # AAC pads the last frame
        # the clap's onset in the decoded audio, at the true time on this camera's clock
        onset = float(gt["clap_onset_audio"][k])
        i = int(np.argmax(np.abs(audio) > 0.6 * np.abs(audio).max()))
        assert abs(i / 48000 - onset) < 0.003
        assert onset == pytest.approx(float(gt["clap_time_ref"]) - float(gt["camera_offsets"][k])
                                      + float(gt["audio_delay"][k]), abs=1e-9)
        with av.open(str(s.path(s.camera(name).video))) as c:
            assert c.streams.video[0].codec_context.name in ("h264", "mpeg4")
            assert c.streams.audio[0].codec_context.name == "aac"


def test_imu_files_match_the_truth(made, truth):
    s, _ = made
    gt, _ = truth
    model = load_subject_model(s)
    names = [str(n) for n in gt["sensor_names"]]
    assert names == list(s.imu_names)
    true_pl = [ImuPlacement(n, s.imu(n).segment, gt["R_BS"][i], gt["position_B"][i]) for i, n in enumerate(names)]
    R_virtual = virtual_orientations(model, gt["poses_imu"], true_pl, gt["R_WI"])
    rms = []
    for i, n in enumerate(names):
        rec = read_xsens_txt(s.path(s.imu(n).data))
        assert rec.rate_hz == 100.0 and rec.n_samples == len(gt["imu_times"])
        np.testing.assert_allclose(rec.t, gt["imu_times"], atol=1e-9)
        err = np.degrees(geodesic_angle(R_virtual[:, i], quat_to_matrix(rec.q_IS_wxyz)))
        rms.append(np.sqrt(np.mean(err ** 2)))
        # the accelerometer and the gyroscope: the clean signal plus small noise
        assert np.median(np.linalg.norm(rec.acc - gt["acc_true"][:, i], axis=1)) < 0.2
        assert np.median(np.linalg.norm(rec.gyr - gt["gyr_true"][:, i], axis=1)) < 0.05
    rms = np.array(rms)
    assert np.all((rms > 0.7 * 2.5) & (rms < 1.3 * 2.5)), rms  # ~ the configured 2.5 deg
    # the session's nominal R_BS is off by the mounting error only
    for i, n in enumerate(names):
        assert np.degrees(geodesic_angle(s.imu(n).R_BS, gt["R_BS"][i])) < 10
    sto = read_opensense_sto(s.path(s.imu_files.orientations))
    q = sto["pelvis_imu"].q_IS_wxyz
    assert np.abs(np.sum(q * read_xsens_txt(s.path(s.imu("pelvis").data)).q_IS_wxyz, axis=1)).min() > 1 - 1e-9


def test_clap_in_the_forearm_accelerometers(made, truth):
    s, _ = made
    gt, _ = truth
    clap_ref = float(gt["clap_time_ref"])
    for side in ("r_forearm", "l_forearm"):
        rec = read_xsens_txt(s.path(s.imu(side).data))
        a = np.linalg.norm(rec.acc, axis=1)
        k = int(np.argmax(np.abs(a - np.median(a))))
        t_ref = rec.t[k] + float(gt["imu_offset"])
        assert abs(t_ref - clap_ref) < 0.03
        assert a[k] > 30.0  # a few g, well above walking


def test_deterministic_for_a_seed(made, tmp_path):
    s, _ = made
    again = synthesize(CFG, tmp_path / "again", progress=False)
    for name in s.camera_names:
        f1, _, _, a1 = _decode(s.path(s.camera(name).video))
        f2, _, _, a2 = _decode(again.path(again.camera(name).video))
        bad = [k for k, (x, y) in enumerate(zip(f1, f2)) if not np.array_equal(x[1], y[1])]
        assert len(f1) == len(f2) and not bad, f"{name}: decoded frames {bad[:10]} differ"
        assert np.array_equal(a1, a2)
        m1 = sorted(glob.glob(str(s.path(s.camera(name).masks) / "*.png")))
        m2 = sorted(glob.glob(str(again.path(again.camera(name).masks) / "*.png")))
        assert [Path(p).name for p in m1] == [Path(p).name for p in m2]
        assert all(filecmp.cmp(p, q, shallow=False) for p, q in zip(m1, m2))
    for e in s.imus:
        assert filecmp.cmp(s.path(e.data), again.path(e.data), shallow=False)
    for rel in ("session.toml", "calibration/cameras.toml", "imu/orientations.sto", "imu/raw.csv",
                "ground_truth/truth.toml"):
        assert filecmp.cmp(s.path(rel), again.path(rel), shallow=False), rel
    g1, g2 = np.load(s.path(s.ground_truth.arrays)), np.load(again.path(again.ground_truth.arrays))
    assert set(g1.files) == set(g2.files) and all(np.array_equal(g1[k], g2[k]) for k in g1.files)


def test_out_dir_rules(made, tmp_path):
    s, _ = made
    with pytest.raises(ValueError, match="exists and is not empty"):
        synthesize(CFG, s.folder, progress=False)
    with pytest.raises(ValueError, match=r"SynthConfig\.duration"):
        SynthConfig(duration=1.0)
    with pytest.raises(ValueError, match="neither a built-in clip"):
        synthesize(SynthConfig(motion="no-such-clip", duration=2.0, width=64, height=48), tmp_path / "x",
                   progress=False)
    assert not list(tmp_path.iterdir())  # nothing left behind on failure


def test_cli(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="vimocap")
    sub = parser.add_subparsers(dest="command")
    synth_cli.add_parser(sub)
    out = tmp_path / "cli"
    args = parser.parse_args(["synth", "--motion", "run", "--out", str(out), "--seed", "3", "--duration", "1.9",
                              "--cameras", "1", "--width", "160", "--height", "96", "--fps", "20", "--no-progress"])
    assert args.func(args) == 0
    assert "wrote session 'synth-run-seed3'" in capsys.readouterr().out
    s = load_session(out)
    assert s.camera_names == ("cam0",) and s.metadata["motion"] == "run"
