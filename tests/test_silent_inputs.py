"""Inputs that must never pass silently (issue #23): folders that are not ours, two runs into one
RESULT, resuming after the session changed, masks missing, image sizes that differ from the
calibration's, a declared fps that disagrees with the video's, and the like."""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from _sessions import synced_synthetic_session

from vimocap.cli.main import main
from vimocap.results.format import RESULT_FILE
from vimocap.session.format import SyncResults
from vimocap.session.io import update_sync
from vimocap.stages.track import FirstPoseConfig, TrackConfig, track_session
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import RefinementConfig, TrackerConfig
from vimocap.session.inputs import InputConfig, load_inputs

LOCK_FILE = ".vimocap.lock"

#: The cheapest tracking there is: IMU mode from the true first pose, a few frames.
QUICK = TrackConfig(
    tracker=TrackerConfig(
        mode="imu", annealing=AnnealingConfig(particles=8, layers=1), refine=RefinementConfig(particles=0)
    ),
    first_pose=FirstPoseConfig(refine=0, restarts=1, method="truth"),
    subject="session",
    checkpoint_every=2,
    inputs=InputConfig(working_width=48, step=6),
)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A small synthetic session (2 cameras, 2.2 s at 25 fps) synchronised with its true clocks."""
    from vimocap.synth import SynthConfig

    root = tmp_path_factory.mktemp("silent")
    return synced_synthetic_session(SynthConfig(body="capsules", duration=2.2, cameras=2, width=160, height=96, fps=25.0, seed=3),
                                    root / "session")


def _copy(session, tmp_path):
    dst = tmp_path / "session"
    shutil.copytree(session, dst)
    return dst


# ---------------------------------------------------------------------------- folders that are not ours
def test_synth_overwrite_refuses_a_folder_that_is_not_a_session(tmp_path, capsys):
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("years of work")
    rc = main(["synth", "--out", str(mine), "--overwrite", "--duration", "2", "--cameras", "1", "--width", "64",
               "--height", "48", "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "not a vimocap session" in err and str(mine) in err
    assert (mine / "chapter1.tex").read_text() == "years of work"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]  # no temporary folder left


def test_track_out_must_not_be_the_session_or_a_foreign_folder(session, tmp_path, capsys):
    before = sorted(p.name for p in session.iterdir())
    assert main(["track", str(session), "--out", str(session), "--mode", "imu", "--no-progress"]) == 2
    assert "is the session folder" in capsys.readouterr().err
    assert sorted(p.name for p in session.iterdir()) == before and not (session / RESULT_FILE).exists()
    other = tmp_path / "notes"
    other.mkdir()
    (other / "model.toml").write_text("mine")
    for extra in ([], ["--overwrite"]):
        assert main(["track", str(session), "--out", str(other), "--mode", "imu", "--no-progress", *extra]) == 2
        err = capsys.readouterr().err
        assert "not a RESULT folder" in err and "model.toml" in err
        assert (other / "model.toml").read_text() == "mine" and not (other / RESULT_FILE).exists()


# ---------------------------------------------------------------------------- one run at a time
def test_a_second_track_into_a_locked_result_is_refused(session, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    # a live process (this test's child) holds the lock
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK_FILE).write_text(f"pid={child.pid}\nhost={os.uname().nodename}\n")
        with pytest.raises(ValueError, match=f"another run \\(pid {child.pid}\\)"):
            track_session(session, out, QUICK)
        assert not (out / RESULT_FILE).exists()
    finally:
        child.kill()
        child.wait()


def test_a_stale_lock_is_taken_over_with_a_warning(session, tmp_path, caplog):
    out = tmp_path / "r"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_FILE).write_text(f"pid={dead.pid}\nhost={os.uname().nodename}\n")
    with caplog.at_level(logging.WARNING):
        res = track_session(session, out, QUICK)
    assert res.complete and res.frames > 0
    assert any("stale lock" in r.getMessage() and str(dead.pid) in r.getMessage() for r in caplog.records)
    assert not (out / LOCK_FILE).exists()  # released


def test_the_lock_is_held_while_tracking_and_refuses_a_second_holder(tmp_path):
    from vimocap._files import folder_lock

    with folder_lock(tmp_path / "x") as path:
        assert path.read_text().startswith(f"pid={os.getpid()}\n")
        with pytest.raises(ValueError, match="another run"), folder_lock(tmp_path / "x"):
            pass
        assert path.exists()
    assert not (tmp_path / "x").exists()  # made by the lock, left empty: removed


# ---------------------------------------------------------------------------- resume after the session changed
def test_resume_after_the_sync_or_calibration_changed_is_refused(session, tmp_path):
    s = _copy(session, tmp_path)
    out = tmp_path / "r"
    part = track_session(s, out, QUICK, stop_after=1)
    assert not part.complete
    # change the IMU offset through the library, as a new 'vimocap sync' would
    from vimocap.session.io import load_session

    sync = load_session(s).sync
    update_sync(s, SyncResults(reference=sync.reference, camera_offsets=sync.camera_offsets,
                               imu_offset=sync.imu_offset + 0.04, method=sync.method))
    with pytest.raises(ValueError, match=r"session changed \(\[sync\] imu_offset\)"):
        track_session(s, out, QUICK)
    # the camera calibration file edited: named too
    update_sync(s, sync)
    cal = s / "calibration" / "cameras.toml"
    cal.write_text(cal.read_text() + "\n# edited\n")
    with pytest.raises(ValueError, match=r"calibration file calibration/cameras\.toml"):
        track_session(s, out, QUICK)
    assert load_result_frames(out) == part.frames  # the checkpoint is kept as it was


def load_result_frames(out) -> int:
    from vimocap.results.format import load_result

    return load_result(out).frames


# ---------------------------------------------------------------------------- masks missing
def test_half_a_cameras_masks_missing_is_refused_naming_the_camera_and_frames(session, tmp_path):
    s = _copy(session, tmp_path)
    masks = sorted((s / "masks" / "cam1").glob("*.png"))
    n = len(masks)
    for p in masks[n // 2:]:
        p.unlink()
    cfg = InputConfig(working_width=48, need_imus=False)
    with pytest.raises(ValueError, match=rf"camera 'cam1': masks/cam1 has no mask file for frames {n // 2}-{n - 1} "):
        load_inputs(s, cfg)
    # a window that has the masks is tracked
    full = load_inputs(session, cfg)
    t_end = full.frame_times[np.flatnonzero(full.camera_frames[:, 1] < n // 2 - 2)[-1]]
    assert load_inputs(s, InputConfig(working_width=48, need_imus=False, end=float(t_end))).frames > 0
    # a gap in the middle is named before any tracking, not met half way through
    k = int(full.camera_frames[full.frames // 4, 1])
    for p in masks[k:k + 4]:
        p.unlink()
    with pytest.raises(ValueError, match=rf"frames {k}-{k + 3}, {n // 2}-{n - 1} "):
        load_inputs(s, InputConfig(working_width=48, need_imus=False, end=float(t_end)))


# ---------------------------------------------------------------------------- image size vs calibration
def test_images_of_another_size_are_a_crop_a_rescale_or_refused():
    from vimocap.vision.camera import Camera
    from vimocap.vision.observations import fit_camera_to_image, image_fit

    cam = Camera.look_at("cam02", 1088, 1920, [[1500.0, 0, 543.5], [0, 1500.0, 959.5], [0, 0, 1]], [3.0, 0.0, 1.0],
                         [0.0, 0.0, 1.0])
    X = np.array([[0.1, 0.2, 1.3], [-0.3, 0.1, 0.5]])
    # the Pose2Sim demo: a few pixels narrower, the same height: a crop (the principal point kept)
    assert image_fit(cam, (1080, 1920)) == "crop"
    np.testing.assert_allclose(fit_camera_to_image(cam, (1080, 1920)).project(X), cam.project(X))
    # half size, the same aspect ratio: the image resized, and so the camera
    half = fit_camera_to_image(cam, (544, 960))
    assert image_fit(cam, (544, 960)) == "rescale" and half.size == (544, 960)
    np.testing.assert_allclose(half.project(X), (cam.project(X) + 0.5) * 0.5 - 0.5, atol=1e-9)
    for size in ((544, 1920), (1000, 1920), (1920, 1088), (1100, 1920)):
        with pytest.raises(ValueError, match=rf"camera 'cam02': the images are {size[0]}x{size[1]} px but its "
                                             rf"calibration is 1088x1920 px"):
            fit_camera_to_image(cam, size)


def _calibrate_at(session, cams, sizes) -> None:
    from vimocap.vision.calib_io import save_calibration

    save_calibration(session / "calibration" / "cameras.toml",
                     [c if size is None else c.resized(*size) for c, size in zip(cams, sizes)])


def test_a_calibration_at_another_resolution_is_rescaled_with_a_warning_or_refused(session, tmp_path, caplog):
    """cam1 calibrated at twice its videos' and masks' size (the same aspect ratio): rescaled, as a
    crop it put the body 487 mm off; a calibration of another aspect ratio: refused by name."""
    from vimocap.session.io import load_cameras, load_session

    s = _copy(session, tmp_path)
    cams = load_cameras(load_session(session))
    _calibrate_at(s, cams, [None, (320, 192)])
    cfg = InputConfig(working_width=48, need_imus=False)
    with caplog.at_level(logging.WARNING):
        got = load_inputs(s, cfg)
    assert any("'cam1'" in r.getMessage() and "160x96" in r.getMessage() and "320x192" in r.getMessage()
               and "rescaled" in r.getMessage() for r in caplog.records)
    want = load_inputs(session, cfg)
    for a, b in zip(got.cameras, want.cameras):
        np.testing.assert_allclose(a.K, b.K, atol=1e-9)
    _calibrate_at(s, cams, [None, (320, 200)])
    with pytest.raises(ValueError, match=r"camera 'cam1': the images are 160x96 px but its calibration is 320x200"):
        load_inputs(s, cfg)


# ---------------------------------------------------------------------------- declared fps vs the video's
def test_a_declared_fps_that_disagrees_with_the_video_is_named_and_the_winner_said(session, tmp_path, caplog):
    s = _copy(session, tmp_path)
    text = (s / "session.toml").read_text()
    head, cam1 = text.split('name = "cam1"', 1)
    (s / "session.toml").write_text(head + 'name = "cam1"' + cam1.replace("fps = 25.0", "fps = 30.0", 1))
    cfg = InputConfig(working_width=48, need_imus=False, keypoints=False)
    with caplog.at_level(logging.WARNING):
        load_inputs(session, cfg)
    assert not [r for r in caplog.records if "fps" in r.getMessage()]  # agreeing rates: no word
    with caplog.at_level(logging.WARNING):
        load_inputs(s, cfg)
    msgs = [r.getMessage() for r in caplog.records if "declares fps" in r.getMessage()]
    assert len(msgs) == 1 and "'cam1'" in msgs[0] and "fps = 30" in msgs[0] and "declares 25 frames/s" in msgs[0]
    assert "the session's 30 is used" in msgs[0]


# ---------------------------------------------------------------------------- Ctrl-C, a full disk, extras
def _quick_cli(monkeypatch, checkpoint_every=2):

    import vimocap.cli.track as track_cli

    monkeypatch.setattr(track_cli, "config_from_args",
                        lambda args: dataclasses.replace(QUICK, checkpoint_every=checkpoint_every))


def test_ctrl_c_ends_with_one_line_saying_what_was_kept(session, tmp_path, monkeypatch, capsys):
    from vimocap.tracking.tracker import Tracker

    _quick_cli(monkeypatch)
    step, calls = Tracker.step, []

    def interrupted(self, *a, **k):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return step(self, *a, **k)

    monkeypatch.setattr(Tracker, "step", interrupted)
    out = tmp_path / "r"
    try:
        rc = main(["track", str(session), "--out", str(out), "--no-progress"])
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C escaped the command as a traceback")
    assert rc == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err == f"vimocap track: interrupted; {out} keeps the checkpoint of 4 frames; run the same command to " \
                  f"resume from it\n"
    assert not (out / LOCK_FILE).exists()  # released: the same command resumes
    monkeypatch.setattr(Tracker, "step", step)
    assert main(["track", str(session), "--out", str(out), "--no-progress"]) == 0


def test_a_full_disk_ends_with_one_line(session, tmp_path, monkeypatch, capsys):
    import errno

    import vimocap.results.format as fmt

    _quick_cli(monkeypatch, checkpoint_every=0)

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(fmt, "write_atomic_bytes", full)
    out = tmp_path / "r"
    try:
        rc = main(["track", str(session), "--out", str(out), "--no-progress"])
    except OSError as exc:
        pytest.fail(f"a full disk escaped the command as a traceback ({exc})")
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"vimocap track: error: No space left on device writing {out / 'result.npz'}; free some "
                          f"space, then no checkpoint was written to {out}; run the same command to start again")
    assert not out.exists()  # the lock and the folder it made are gone


@pytest.mark.parametrize("extra, blocked, argv", [
    ("batch", ("dask", "dask.distributed", "distributed"), ["batch", "SESSION", "--out", "OUT"]),
    ("view", ("rerun",), ["view", "SESSION", "--out", "OUT/v.rrd"]),
])
def test_batch_and_view_without_their_extra_say_which_to_install(extra, blocked, argv, session, tmp_path,
                                                                 monkeypatch, capsys):
    for m in blocked:
        monkeypatch.setitem(sys.modules, m, None)  # import of it fails, as where it is not installed
    out = tmp_path / "out"
    argv = [a.replace("SESSION", str(session)).replace("OUT", str(out)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"pip install -e '.[{extra}]'" in err and f"the {extra!r} extra" in err
    assert not out.exists()


# ---------------------------------------------------------------------------- [imu] files
def test_the_imu_files_of_session_toml_are_read_and_checked_at_load(session, tmp_path):
    from vimocap.session.io import load_session

    s = _copy(session, tmp_path)
    raw = s / "imu" / "raw.csv"
    lines = raw.read_text().splitlines()
    raw.write_text("\n".join(lines[:5] + [lines[5].replace(",", ",oops", 1)] + lines[6:]) + "\n")
    with pytest.raises(ValueError, match=r"\[imu\] field 'raw': .*raw.csv: line 6: a field is not a number"):
        load_session(s)
    raw.write_text("\n".join(lines[:5] + [lines[3]] + lines[6:]) + "\n")  # time going back
    with pytest.raises(ValueError, match=r"\[imu\] field 'raw': .*raw.csv: line 6: .*a time after"):
        load_session(s)
    raw.write_text("\n".join(lines) + "\n")
    sto = s / "imu" / "orientations.sto"
    text = sto.read_text()
    sto.write_text(text.replace("l_thigh_imu", "left_thigh_imu"))
    with pytest.raises(ValueError, match=r"\[imu\] field 'orientations': 'imu/orientations.sto' has no orientation "
                                         r"column for sensors \['l_thigh'\]"):
        load_session(s)
    sto.write_text(text[: len(text) // 2].rsplit("\t", 1)[0] + "\n")  # cut off in a row
    with pytest.raises(ValueError, match=r"\[imu\] field 'orientations': .*orientations.sto"):
        load_session(s)
    sto.write_text(text)
    assert load_session(s).imu_files.raw == "imu/raw.csv"


# ---------------------------------------------------------------------------- calibrations that cannot be right
def test_calibrations_that_cannot_be_right_are_named_before_tracking(session, tmp_path, caplog):

    from vimocap.session.io import load_cameras, load_session
    from vimocap.vision.calib_io import save_calibration
    from vimocap.vision.camera import calibration_warnings, intrinsic_matrix

    cams = load_cameras(load_session(session))
    assert calibration_warnings(cams) == []
    c0, c1 = cams
    # cam1 turned about its own vertical axis by 180 degrees: it looks away from the subject
    flip = np.diag([-1.0, 1.0, -1.0])
    R = flip @ c1.R_CW
    away = dataclasses.replace(c1, R_CW=R, t_CW=-R @ c1.center_W)
    got = calibration_warnings([c0, away])
    assert len(got) == 1 and got[0].startswith("camera 'cam1': the subject is behind it")
    off = dataclasses.replace(c0, K=intrinsic_matrix(c0.fx, c0.fy, 1.5 * c0.width, c0.cy))
    got = calibration_warnings([off, c1])
    assert len(got) == 1 and "camera 'cam0': the principal point (240.0" in got[0] and "off its 160x96" in got[0]
    folds = dataclasses.replace(c1, dist=[-1.0, 0.0, 0.0, 0.0, 0.0])
    got = calibration_warnings([c0, folds])
    assert len(got) == 1 and got[0].startswith("camera 'cam1': its distortion [-1.0, 0.0, 0.0, 0.0, 0.0] folds back")
    assert calibration_warnings([c0, dataclasses.replace(c1, dist=[-0.05, 0.01, 0.0, 0.0, 0.0])]) == []
    # and the tracking's inputs say so, by camera
    s = _copy(session, tmp_path)
    save_calibration(s / "calibration" / "cameras.toml", [c0, away])
    with caplog.at_level(logging.WARNING):
        load_inputs(s, InputConfig(working_width=48, need_imus=False, keypoints=False))
    assert any("camera 'cam1': the subject is behind it" in r.getMessage() for r in caplog.records)


def test_a_real_calibration_gives_no_warning(shared_data):
    from vimocap.vision.calib_io import read_qualisys_qca
    from vimocap.vision.camera import calibration_warnings

    cams = read_qualisys_qca(shared_data / "pose2sim_demo" / "calibration" / "Calib.qca.txt")
    assert len(cams) == 4 and calibration_warnings(cams) == [] and calibration_warnings(cams[:2]) == []


def test_the_lock_of_a_killed_unreaped_process_is_stale(tmp_path):
    from vimocap._files import folder_lock

    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    (tmp_path / LOCK_FILE).write_text(f"pid={child.pid}\nhost={os.uname().nodename}\n")
    try:
        with pytest.raises(ValueError, match="another run"), folder_lock(tmp_path):
            pass
        child.kill()
        import time

        for _ in range(100):  # until the kernel has made it a zombie (not reaped: no wait() yet)
            with open(f"/proc/{child.pid}/stat") as fh:
                stat = fh.read()
            if stat.rsplit(")", 1)[1].split()[0] == "Z":
                break
            time.sleep(0.01)
        with folder_lock(tmp_path) as path:
            assert path.read_text().startswith(f"pid={os.getpid()}\n")
    finally:
        child.kill()
        child.wait()
