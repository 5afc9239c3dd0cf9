"""``vimocap view``: a result written as a rerun .rrd recording, read back."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
import pytest

from vimocap.body.fk import forward_kinematics
from vimocap.results import load_result, save_result, truth_result
from vimocap.session import load_session, update_sync
from vimocap.session.format import SyncResults
from vimocap.synth import SynthConfig, synthesize
from vimocap.view import FRAME_TIMELINE, TIMELINE, ViewConfig, write_recording
from vimocap.view import rerun_writer as rw

CAMERAS = ("cam0", "cam1")


@pytest.fixture(scope="module")
def result_folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("view")
    session = synthesize(SynthConfig(body="capsules", duration=2.4, cameras=len(CAMERAS), width=160, height=96, fps=25.0, seed=5),
                         root / "session", progress=False)
    with np.load(session.path(session.ground_truth.arrays)) as z:  # the true offsets as the [sync] result
        offsets = {str(n): float(o) for n, o in zip(z["camera_names"], z["camera_offsets"])}
    update_sync(session.folder, SyncResults(reference="cam0", camera_offsets=offsets, method="truth"))
    return save_result(truth_result(root / "session"), root / "result")


def _video_frames(session, camera: str) -> int:
    with np.load(session.path(session.ground_truth.arrays)) as z:
        return int(z[f"frame_times_{camera}"].shape[0])


def _read_back(path: Path) -> dict[str, dict]:
    """entity path -> {"rows": n, "times": set of TIMELINE values (ns), "static": bool}."""
    chunk = pytest.importorskip("rerun.chunk", reason="this rerun has no .rrd reader (rerun.chunk.RrdReader)")
    out: dict[str, dict] = {}
    for c in chunk.RrdReader(path).stream().to_chunks():
        e = out.setdefault(c.entity_path, {"rows": 0, "times": set(), "static": False})
        e["rows"] += c.num_rows
        e["static"] |= c.is_static
        if TIMELINE in c.timeline_names:
            col = c.to_record_batch().column(TIMELINE).cast("int64")
            e["times"].update(col.to_pylist())
    return out


def test_recording_holds_cameras_images_skeleton_body_imus(result_folder, tmp_path):
    pytest.importorskip("rerun")
    result = load_result(result_folder)
    session = load_session(result.session_path())
    out = tmp_path / "view.rrd"
    assert write_recording(result, out, ViewConfig(image_width=80)) == out
    assert out.stat().st_size > 20_000
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed into place

    T = result.frames
    ents = _read_back(out)
    for ent in ("/world/skeleton/joints", "/world/skeleton/bones", "/world/body", "/world/imus/axes",
                "/world/imus/origins"):
        assert ents[ent]["rows"] == T, ent
        assert len(ents[ent]["times"]) == T, ent
    expected = {int(round(t * 1e9)) for t in result.times}
    assert ents["/world/skeleton/joints"]["times"] == expected
    frames = rw.camera_frame_numbers(session, result.times, result.arrays["frame_index"])
    for cam in CAMERAS:  # static pose + pinhole, then an image at each time point the video covers
        shown = int(np.count_nonzero((frames[cam] >= 0) & (frames[cam] < _video_frames(session, cam))))
        assert shown > T // 2
        e = ents[f"/world/cameras/{cam}"]
        assert e["static"] and e["rows"] == shown + 2 and len(e["times"]) == shown, cam
    assert len(ents["/world/cameras/cam0"]["times"]) == T  # the reference camera covers every frame


def test_every_no_images_via_cli(result_folder, tmp_path):
    pytest.importorskip("rerun")
    from vimocap.cli import view

    parser = argparse.ArgumentParser(prog="vimocap")
    view.add_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "small.rrd"
    args = parser.parse_args(["view", str(result_folder), "--out", str(out), "--every", "4", "--no-images"])
    assert args.func(args) == 0
    T = len(range(0, load_result(result_folder).frames, 4))
    ents = _read_back(out)
    assert len(ents["/world/skeleton/joints"]["times"]) == T
    assert ents["/world/cameras/cam0"]["rows"] == 2  # pose + pinhole only
    args = parser.parse_args(["view", str(result_folder), "--every", "0"])
    with pytest.raises(ValueError, match="every"):
        args.func(args)


def test_missing_rerun_names_the_extra(result_folder, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    with pytest.raises(ImportError, match=r"pip install 'vimocap\[view\]'"):
        write_recording(result_folder, tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()


def test_bad_output_names(result_folder, tmp_path):
    with pytest.raises(ValueError, match=r"\.rrd"):
        write_recording(result_folder, tmp_path / "view.txt")
    with pytest.raises(ValueError, match="does not exist"):
        write_recording(result_folder, tmp_path / "nope" / "view.rrd")


def test_geometry_helpers(result_folder, caplog):
    result = load_result(result_folder)
    session = load_session(result.session_path()).with_sync(None)
    model = result.model
    R_WB, p_WB = forward_kinematics(model, result.poses)

    # capsules: start + q (0, 0, length) is the far end p1 in the world
    start, q, length, _radius, seg = rw.capsule_poses(model, R_WB, p_WB)
    _, p0, p1, _ = model.capsule_arrays()
    far = start + rw._rotate_z(q, length)
    assert np.allclose(far, p_WB[:, seg] + np.einsum("tkij,kj->tki", R_WB[:, seg], p1), atol=1e-9)
    assert np.allclose(start, p_WB[:, seg] + np.einsum("tkij,kj->tki", R_WB[:, seg], p0), atol=1e-12)
    u = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]])
    from vimocap.geometry.quaternions import quat_to_matrix
    assert np.allclose(quat_to_matrix(rw._quat_z_to(u))[..., :, 2], u, atol=1e-12)

    # bones: every non-root segment hangs from its parent's joint
    names = [str(n) for n in result.arrays["joint_names"]]
    pairs = rw.bone_pairs(model, names)
    assert len(pairs) == model.n_segments - 1 + len(model.sites)

    # IMU frames: R_WS = R_WI R_IS = R_WB R_BS; origins from the entries' position_B
    a = result.arrays
    R_WS, origin = rw.sensor_frames(model, a["sensor_names"], a["q_IS_virtual_wxyz"], a["R_WI"], a["R_BS"], R_WB, p_WB,
                                    session)
    idx = [model.segment_index(session.imu(str(n)).segment) for n in a["sensor_names"]]
    assert np.allclose(R_WS, np.einsum("tnij,njk->tnik", R_WB[:, idx], a["R_BS"]), atol=1e-9)
    e = session.imu(str(a["sensor_names"][0]))
    assert np.allclose(origin[:, 0], p_WB[:, idx[0]] + R_WB[:, idx[0]] @ e.position_B, atol=1e-12)
    # without a session: segments found from the orientations, origins at the segment origins
    _, origin0 = rw.sensor_frames(model, a["sensor_names"], a["q_IS_virtual_wxyz"], a["R_WI"], a["R_BS"], R_WB, p_WB)
    assert np.allclose(origin0, p_WB[:, idx], atol=1e-12)

    # camera frames: the reference camera shows frame_index, the others by the [sync] offsets
    t, fi = result.times, a["frame_index"]
    with caplog.at_level(logging.WARNING, logger="vimocap.view"):
        plain = rw.camera_frame_numbers(session, t, fi)
    assert "no [sync] section" in caplog.text
    assert np.array_equal(plain["cam0"], fi) and np.array_equal(plain["cam1"], np.rint(t * 25.0).astype(int))
    synced = session.with_sync(SyncResults(reference="cam1", camera_offsets={"cam0": 0.4, "cam1": 0.0}))
    frames = rw.camera_frame_numbers(synced, t, fi)
    assert np.array_equal(frames["cam1"], fi)
    assert np.array_equal(frames["cam0"], np.rint((t - 0.4) * 25.0).astype(int))

    # pinhole: OpenCV pixel centres at integers, rerun's at half-integers
    cam = session_cameras(session)[0]
    K = rw._pinhole_K(cam, 0.5)
    assert np.isclose(K[0, 2], (cam.cx + 0.5) * 0.5) and np.isclose(K[1, 1], cam.fy * 0.5)


def session_cameras(session):
    from vimocap.session.io import load_cameras

    return load_cameras(session)


def test_view_config_validates():
    for bad in ({"every": 0}, {"every": 1.5}, {"image_width": 0}, {"jpeg_quality": 101}, {"axis_length": -1.0},
                {"images": "yes"}):
        with pytest.raises(ValueError):
            ViewConfig(**bad)
    assert FRAME_TIMELINE != TIMELINE


def test_unreadable_session_still_writes_the_body(result_folder, tmp_path, caplog):
    pytest.importorskip("rerun")
    result = load_result(result_folder).with_arrays(session=str(tmp_path / "gone"))
    out = tmp_path / "body.rrd"
    with caplog.at_level(logging.WARNING, logger="vimocap.view"):
        write_recording(result, out)
    assert "not readable" in caplog.text
    ents = _read_back(out)
    assert not any(e.startswith("/world/cameras") for e in ents)
    assert len(ents["/world/imus/axes"]["times"]) == result.frames
