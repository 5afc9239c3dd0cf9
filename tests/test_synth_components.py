"""Synthetic-session building blocks: clips, the scene motion, rig, images, audio, IMU files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vimocap.body import forward_kinematics, joint_positions, save_bvh
from vimocap.geometry import geodesic_angle
from vimocap.io import read_imu, read_opensense_sto, read_xsens_txt
from vimocap.sensors import ImuSignals, default_placement, virtual_imu_from_derivatives
from vimocap.synth import BUILTIN_CLIPS, resolve_motion
from vimocap.synth.audio import AudioConfig, camera_track, room_impulse_response, scene_soundtrack
from vimocap.synth.imus import write_imu_files
from vimocap.synth.motion import ClapConfig, PathConfig, build_scene_motion, close_loop
from vimocap.synth.rig import RigConfig, make_rig
from vimocap.synth import video as video_mod
from vimocap.synth.scene import (
    FrameRenderer,
    SceneConfig,
    make_appearance,
    make_background,
    make_lighting,
    scene_light,
)
from vimocap.vision.render import project_capsules, render_silhouettes


@pytest.fixture(scope="module")
def walk():
    return resolve_motion("walk")


@pytest.fixture(scope="module")
def scene(walk):
    return build_scene_motion(walk.model, walk.trajectory, -1.0, 6.0, rng=3)


def test_builtin_clips_and_paths(tmp_path, walk):
    assert set(BUILTIN_CLIPS) >= {"walk", "run", "jump", "kick", "punch"}
    assert walk.trajectory.loop and walk.trajectory.n_frames == 39
    kick = resolve_motion("kick")
    assert not kick.trajectory.loop
    path = tmp_path / "walk.bvh"
    save_bvh(path, walk.model, walk.trajectory)
    from_bvh = resolve_motion(path)
    assert from_bvh.name == "walk" and from_bvh.trajectory.n_frames == 39
    np.testing.assert_allclose(joint_positions(walk.model, from_bvh.trajectory.poses),
                               joint_positions(walk.model, walk.trajectory.poses), atol=1e-4)
    with pytest.raises(ValueError, match="neither a built-in clip nor an existing file"):
        resolve_motion("moonwalk")
    bad = tmp_path / "bad.txt"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.txt: not valid JSON"):
        resolve_motion(bad)


def test_close_loop_removes_the_seam(walk):
    m, traj = walk.model, walk.trajectory
    closed = close_loop(m, traj)
    R0 = forward_kinematics(m, closed.poses[[0, -1]])[0]
    R_raw = forward_kinematics(m, traj.poses[[0, -1]])[0]
    # joint rotations relative to the pelvis match at the seam (the raw clip is 28 deg off)
    rel = np.swapaxes(R0[:, :1], -1, -2) @ R0
    rel_raw = np.swapaxes(R_raw[:, :1], -1, -2) @ R_raw
    assert np.degrees(geodesic_angle(rel_raw[0], rel_raw[1])).max() > 20
    assert np.degrees(geodesic_angle(rel[0], rel[1])).max() < 0.5


def test_scene_motion_clap_and_smoothness(walk, scene):
    m = walk.model
    names = m.joint_position_names
    t = np.arange(-1.0, 6.0, 0.005)
    jp = joint_positions(m, scene.poses_at(t))
    gap = np.linalg.norm(jp[:, names.index("r_hand")] - jp[:, names.index("l_hand")], axis=1)
    at = lambda s: int(np.argmin(np.abs(t - s)))  # noqa: E731
    assert gap[at(scene.clap_time)] < 0.06 and gap[at(0.0)] > 0.2 and gap[at(1.6)] > 0.2
    np.testing.assert_allclose(scene.clap_position_W,
                               0.5 * (jp[at(0.75), names.index("r_hand")] + jp[at(0.75), names.index("l_hand")]),
                               atol=1e-9)
    # standing still before the prelude; the feet stay on the ground
    assert np.abs(np.diff(jp[t < 0.25], axis=0)).max() < 1e-9
    assert abs(np.median(jp[:, names.index("r_heel"), 2].min())) < 0.05
    # a realistic accelerometer: walking stays below 3 g, the clap is the largest event of the forearms
    pl = default_placement(m)
    ti = np.arange(-0.5, 5.5, 0.01)
    x, xd, xdd = scene.derivatives_at(ti)
    sig = virtual_imu_from_derivatives(m, x, xd, xdd, ti, pl)
    a = np.linalg.norm(sig.acc_S, axis=2)
    assert a[:, sig.index("pelvis")].max() < 30
    fore = a[:, sig.index("r_forearm")] + a[:, sig.index("l_forearm")]
    assert abs(ti[np.argmax(fore)] - scene.clap_time) < 0.03


def test_circle_path_stays_in_the_volume(walk):
    s = build_scene_motion(walk.model, walk.trajectory, -1.0, 12.0, path=PathConfig(radius=1.3, centre=(0.5, -0.2)),
                           rng=0)
    assert s.path == "circle"
    pel = s.poses_at(np.arange(2.0, 12.0, 0.05))[:, :2] - np.array([0.5, -0.2])
    r = np.linalg.norm(pel, axis=1)
    assert 1.0 < r.min() and r.max() < 1.6
    straight = build_scene_motion(walk.model, walk.trajectory, -1.0, 12.0, path=PathConfig(path="straight"), rng=0)
    assert straight.path == "straight"


def test_config_validation():
    with pytest.raises(ValueError, match=r"ClapConfig\.lead"):
        ClapConfig(lead=0.8)
    with pytest.raises(ValueError, match=r"RigConfig\.width: expected an even number"):
        RigConfig(width=961)
    with pytest.raises(ValueError, match=r"AudioConfig\.clap_level"):
        AudioConfig(clap_level=(0.5, 1.5))
    with pytest.raises(ValueError, match=r"PathConfig\.path"):
        PathConfig(path="zigzag")


def test_rig_keeps_the_subject_in_view(walk, scene):
    pts = joint_positions(walk.model, scene.poses_at(np.arange(-1.0, 6.0, 0.1)))
    rig = make_rig(RigConfig(), pts, rng=5)
    assert len(rig.cameras) == 4
    for cam in rig.cameras:
        d = np.linalg.norm(cam.center_W[:2] - rig.target_W[:2])
        assert 3.0 <= d <= 10.0 and 1.0 <= cam.center_W[2] <= 2.0
        assert 0.8 * 960 <= cam.fx <= 1.0 * 960 and cam.dist[0] < 0
        uv, ok = cam.project_with_mask(pts)
        assert ok.all() and cam.in_image(uv).all()
    psi = math.degrees(math.atan2(rig.R_WI[1, 0], rig.R_WI[0, 0]))
    assert 20 <= abs(psi) <= 60 and np.allclose(rig.R_WI[2], [0, 0, 1])
    assert np.array_equal(make_rig(RigConfig(align_world=True), pts, rng=5).R_WI, np.eye(3))
    again = make_rig(RigConfig(), pts, rng=5)
    assert all(a.is_close(b, atol=0) for a, b in zip(rig.cameras, again.cameras))


def test_frames_and_masks(walk, scene):
    model = walk.model
    pts = joint_positions(model, scene.poses_at(np.arange(-1.0, 6.0, 0.1)))
    rig = make_rig(RigConfig(cameras=2, width=320, height=180), pts, rng=1)
    cam = rig.cameras[0]
    cfg = SceneConfig()
    bg = make_background(cam, cfg, 9.0, rig.target_W, rng=2)
    assert bg.image.shape == (180, 320, 3) and np.isfinite(bg.floor_xy[..., 0]).mean() > 0.2
    t = np.linspace(0.5, 5.5, 12)
    poses = scene.poses_at(t)
    light = make_lighting(t, scene_light(t, cfg, 4), cfg, rng=3)
    rend = FrameRenderer(model, cam, bg, make_appearance(model, 5), cfg, rng=6)
    out = list(rend.render(poses, light))
    sil = render_silhouettes(project_capsules(model, [cam], poses))[:, 0]
    for (frame, mask), s in zip(out, sil):
        assert frame.shape == (180, 320, 3) and frame.dtype == np.uint8
        assert np.array_equal(mask, s * 255)  # exactly the silhouette renderer
    frames = np.stack([f for f, _ in out]).astype(float)
    masks = np.stack([m for _, m in out]) > 0
    # background subtraction against the median frame is imperfect: the light changes
    diff = np.abs(frames - np.median(frames, axis=0)).max(axis=-1)
    assert (diff[~masks] > 8).mean() > 0.01
    # the same seed gives the same frames
    rend2 = FrameRenderer(model, cam, make_background(cam, cfg, 9.0, rig.target_W, rng=2), make_appearance(model, 5),
                          cfg, rng=6)
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(out, rend2.render(poses, light)))


def test_audio_delays_and_clap():
    cfg = AudioConfig(rate=16000)
    src = scene_soundtrack(-2.0, 4.0, 0.75, cfg, rng=1)
    assert src.samples.shape == (int(6 * 16000) + 1,)
    h = room_impulse_response(16000, 0.4, 3.0, rng=2)
    assert h[0] == 1.0 and abs(np.sum(h[1:] ** 2) - 10 ** -0.3) < 1e-9
    n = 4 * 16000
    a, ia = camera_track(src, -1.0, n, 3.0, cfg, rng=3)
    b, ib = camera_track(src, -0.5, n, 6.0, cfg, rng=4)
    assert a.dtype == np.float32 and a.shape == (n,) and np.abs(a).max() <= 1.0
    assert ia["clap_onset"] == pytest.approx(0.75 + 3.0 / 343.0 + 1.0)
    for y, info in ((a, ia), (b, ib)):
        i = int(np.argmax(np.abs(y) > 0.5 * np.abs(y).max()))
        assert abs(i / 16000 - info["clap_onset"]) < 0.002
    # the fractional delay is exact: the clap's cross-correlation peak between the two tracks
    seg = lambda y, t0: y[int(t0 * 16000):int(t0 * 16000) + 400].astype(float)  # noqa: E731
    xa, xb = seg(a, ia["clap_onset"] - 0.005), seg(b, ib["clap_onset"] - 0.005)
    c = np.correlate(xa, xb, "full")
    k = int(np.argmax(c))
    assert abs(k - (len(xb) - 1)) <= 2  # aligned to within the sample grid after the known shifts


def test_imu_files_read_back(tmp_path, walk, scene):
    pl = default_placement(walk.model)
    t = np.arange(300) / 100.0
    x, xd, xdd = scene.derivatives_at(t - 0.5)
    sig = virtual_imu_from_derivatives(walk.model, x, xd, xdd, t - 0.5, pl)
    sig = ImuSignals(t, sig.names, sig.R_IS, sig.acc_S, sig.gyr_S)
    info = write_imu_files(tmp_path, sig, 100.0, rng=1)
    for j, name in enumerate(sig.names):
        rec = read_xsens_txt(tmp_path / info["sensors"][name])
        assert rec.rate_hz == 100.0 and rec.n_samples == 300
        np.testing.assert_allclose(rec.t, t, atol=1e-12)
        np.testing.assert_allclose(rec.acc, sig.acc_S[:, j], atol=1e-6)
        np.testing.assert_allclose(rec.gyr, sig.gyr_S[:, j], atol=1e-6)
        assert np.abs(np.sum(rec.q_IS_wxyz * sig.q_IS_wxyz[:, j], axis=1)).min() > 1 - 1e-9
        assert read_imu(tmp_path / info["sensors"][name]).n_samples == 300
    sto = read_opensense_sto(tmp_path / info["orientations"])
    assert list(sto) == [f"{n}_imu" for n in sig.names]
    raw = np.loadtxt(tmp_path / info["raw"], delimiter=",", skiprows=1)
    assert raw.shape == (300, 1 + 6 * len(sig.names))
    np.testing.assert_allclose(raw[:, 1:4], sig.acc_S[:, 0], rtol=1e-8, atol=1e-9)


def test_video_writer_and_fallback(tmp_path, monkeypatch, caplog):
    import av

    rng = np.random.default_rng(0)
    frames = [(rng.random((48, 64, 3)) * 255).astype(np.uint8) for _ in range(10)]
    audio = (0.1 * rng.standard_normal(int(10 / 20 * 48000))).astype(np.float32)
    monkeypatch.setattr(av, "codecs_available", set(av.codecs_available) - {"libx264"})
    with caplog.at_level("WARNING"), video_mod.VideoWriter(tmp_path / "v.mp4", 64, 48, 20.0, audio, 48000) as w:
        for f in frames:
            w.write(f)
    assert "no libx264" in caplog.text
    with av.open(str(tmp_path / "v.mp4")) as c:
        assert c.streams.video[0].codec_context.name == "mpeg4"
        times = [f.time for f in c.decode(video=0)]
    np.testing.assert_allclose(times, np.arange(10) / 20.0, atol=1e-6)
    with pytest.raises(ValueError, match="frame size must be even"):
        video_mod.VideoWriter(tmp_path / "odd.mp4", 63, 48, 20.0)
