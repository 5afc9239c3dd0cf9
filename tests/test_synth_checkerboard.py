"""The calibrated variant's inputs (vimocap.synth.checkerboard): rendered hand-held boards whose
detected corners land on the projections of the board's corners, one corner order whatever the
detector chose (vimocap.calibration.canonical_corner_order), intrinsics recovered from the
rendered views, and the scene-point survey that sets the extrinsics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vimocap.calibration import (
    Checkerboard,
    calibrate_intrinsics,
    canonical_corner_order,
    detect_checkerboard,
    extrinsics_from_survey,
)
from vimocap.geometry.rotations import geodesic_angle
from vimocap.synth.checkerboard import (
    BoardViewsConfig,
    hand_held_poses,
    pixel_rays,
    render_board,
    rig_centre,
    scene_point_survey,
    write_calibration_views,
)
from vimocap.vision import Camera, intrinsic_matrix

BOARD = Checkerboard(7, 10, 0.05)


def _rig() -> list[Camera]:
    """Four cameras 4-5 m around a point 1 m up, mild barrel distortion (the synthetic rig's kind)."""
    cams = []
    for k, (az, d, h) in enumerate(((0.3, 4.5, 1.4), (1.9, 4.0, 1.7), (3.4, 4.8, 1.8), (4.8, 4.2, 1.2))):
        eye = [d * math.cos(az), d * math.sin(az), h]
        cams.append(Camera.look_at(f"cam{k}", 640, 360, intrinsic_matrix(560.0 + 20 * k, 560.0 + 20 * k, 321.0, 178.5),
                                   eye_W=eye, target_W=[0.1, -0.2, 1.0], dist=[-0.08 + 0.01 * k, 0.01, 0.0, 0.0, 0.0]))
    return cams


CAMS = _rig()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rendered_corners_are_found_where_the_board_projects(seed):
    rng = np.random.default_rng(seed)
    cam = CAMS[seed]
    rays = pixel_rays(cam)
    for R, t in hand_held_poses(cam, BOARD, 2, rng=rng):
        img = render_board(cam, BOARD, R, t, rng=rng, noise=2.0, blur_px=0.6, rays=rays)
        found = detect_checkerboard(img, BOARD)
        assert found is not None
        corners = canonical_corner_order(img, found, BOARD)
        truth = cam.with_pose(R, t).project(BOARD.object_points())
        # sub-pixel corners through the lens distortion, in the order object_points describes
        assert np.abs(corners - truth).max() < 0.35


def test_every_order_the_detector_may_give_comes_back_to_one():
    rng = np.random.default_rng(3)
    cam = CAMS[1]
    (R, t), = hand_held_poses(cam, BOARD, 1, rng=rng)
    img = render_board(cam, BOARD, R, t)
    truth = cam.with_pose(R, t).project(BOARD.object_points())
    g = truth.reshape(BOARD.rows, BOARD.columns, 2)
    orders = {"as is": g, "half turn": g[::-1, ::-1], "rows reversed": g[::-1], "columns reversed": g[:, ::-1]}
    for name, o in orders.items():
        np.testing.assert_array_equal(canonical_corner_order(img, o.reshape(-1, 2), BOARD), truth, err_msg=name)
    # a symmetric board (even sum of corner counts) gets the handedness fix only
    sym = Checkerboard(6, 8, 0.05)
    (R, t), = hand_held_poses(cam, sym, 1, rng=rng)
    truth = cam.with_pose(R, t).project(sym.object_points())
    flipped = truth.reshape(sym.rows, sym.columns, 2)[::-1].reshape(-1, 2)
    np.testing.assert_array_equal(canonical_corner_order(render_board(cam, sym, R, t), flipped, sym), truth)
    with pytest.raises(ValueError, match="corners"):
        canonical_corner_order(img, truth[:5], BOARD)


def test_intrinsics_from_the_rendered_views(tmp_path):
    rng = np.random.default_rng(4)
    cam = CAMS[2]
    paths = write_calibration_views([cam], tmp_path, BoardViewsConfig(views=8), rng=rng)
    assert [p.name for p in paths["cam2"]] == [f"hand_{k:02d}.png" for k in range(8)]
    res = calibrate_intrinsics(paths["cam2"], BOARD)
    K = np.asarray(res.K)
    assert res.rms_px < 0.3
    np.testing.assert_allclose([K[0, 0], K[1, 1]], [cam.fx, cam.fy], rtol=0.01)
    np.testing.assert_allclose([K[0, 2], K[1, 2]], [cam.cx, cam.cy], atol=3.0)
    assert abs(np.asarray(res.dist)[0] - cam.dist[0]) < 0.015


def test_the_scene_survey_sets_the_extrinsics_within_its_stated_errors():
    c = rig_centre(CAMS)
    assert np.linalg.norm(c[:2] - [0.1, -0.2]) < 1e-6 and abs(c[2] - 1.0) < 1e-6  # every axis meets there
    exact = scene_point_survey(CAMS, rng=np.random.default_rng(5), click_px=0.0, measure_m=0.0)
    assert exact.points_W.shape == (12, 3) and np.ptp(exact.points_W[:, 2]) > 0.5  # not coplanar
    for cam in CAMS:
        ok = np.isfinite(exact.clicks[cam.name]).all(axis=1)
        assert ok.sum() >= 6
    for name, res in extrinsics_from_survey(CAMS, exact).items():
        cam = next(c for c in CAMS if c.name == name)
        assert geodesic_angle(res.R_CW, cam.R_CW) < 1e-6 and np.linalg.norm(res.t_CW - cam.t_CW) < 1e-6
    errs = []
    for seed in range(6):
        noisy = scene_point_survey(CAMS, rng=np.random.default_rng(10 + seed), click_px=1.0, measure_m=0.005)
        for cam in CAMS:
            res = extrinsics_from_survey([cam], noisy)[cam.name]
            errs.append(np.rad2deg(geodesic_angle(res.R_CW, cam.R_CW)))
            assert 0.4 < res.rms_px < 3.0  # the 1 px clicks and 5 mm marks show in the residual
    # a user's scene calibration: a fraction of a degree, never several
    assert np.median(errs) < 0.8 and max(errs) < 2.5


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="views"):
        BoardViewsConfig(views=2)
    with pytest.raises(ValueError, match="distance"):
        BoardViewsConfig(distance=(2.0, 1.0))
    with pytest.raises(ValueError, match=r"cam0.*in view"):
        hand_held_poses(CAMS[0], Checkerboard(7, 10, 0.5), 1, rng=np.random.default_rng(0), distance=(0.2, 0.3))
    with pytest.raises(ValueError, match="noise: needs rng"):
        render_board(CAMS[0], BOARD, np.eye(3), [0, 0, 1.0], noise=1.0)
    with pytest.raises(ValueError, match="rays"):
        render_board(CAMS[0], BOARD, np.eye(3), [0, 0, 1.0], rays=np.zeros((4, 10, 10, 3)))


def test_survey_file_round_trip_and_named_errors(tmp_path):
    from vimocap.calibration import read_survey, write_survey

    s = scene_point_survey(CAMS, rng=np.random.default_rng(6))
    p = write_survey(tmp_path / "survey.toml", s)
    back = read_survey(p)
    assert back.names == s.names
    np.testing.assert_array_equal(back.points_W, s.points_W)
    for cam in CAMS:  # exact, NaN (out of view) included
        np.testing.assert_array_equal(back.clicks[cam.name], s.clicks[cam.name])
    text = p.read_text()
    bad = {"format": text.replace('format = "vimocap.survey"', 'format = "other"'),
           "(floor_0).xyz": text.replace("xyz = [", "xyz = [1.0, ", 1),
           "cameras.cam0.nowhere": text.replace("[cameras.cam0]", "[cameras.cam0]\nnowhere = [1.0, 2.0]"),
           "not valid TOML": text + "\n[[[",
           "unique": text.replace('name = "floor_1"', 'name = "floor_0"')}
    for word, content in bad.items():
        (tmp_path / "bad.toml").write_text(content)
        with pytest.raises(ValueError, match=r"bad\.toml") as err:
            read_survey(tmp_path / "bad.toml")
        assert word in str(err.value), (word, str(err.value))
    with pytest.raises(ValueError, match="no clicks for camera 'cam9'"):
        extrinsics_from_survey([dataclasses.replace(CAMS[0], name="cam9")], s)
    few = dataclasses.replace(s, clicks={"cam0": np.where(np.arange(12)[:, None] < 3, s.clicks["cam0"], np.nan)})
    with pytest.raises(ValueError, match=r"camera 'cam0' \(3 marks clicked\)"):
        extrinsics_from_survey([CAMS[0]], few)


def test_calibrate_cameras_cli_places_the_cameras_by_the_survey(tmp_path, capsys):
    import argparse
    import json

    from vimocap.calibration import write_survey
    from vimocap.cli import calibrate as cli
    from vimocap.vision import load_calibration
    from vimocap.vision.calib_io import load_calibration_metadata

    rng = np.random.default_rng(7)
    cams = CAMS[:2]
    write_calibration_views(cams, tmp_path / "views", BoardViewsConfig(views=6), rng=rng)
    survey = write_survey(tmp_path / "survey.toml", scene_point_survey(cams, rng=rng))
    parser = argparse.ArgumentParser(prog="vimocap")
    cli.add_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "rig.toml"
    args = parser.parse_args(["calibrate", "cameras", "--images", *(str(tmp_path / "views" / c.name) for c in cams),
                              "--board", "7x10", "--square", "0.05", "--survey", str(survey), "--out", str(out), "--json"])
    assert args.func(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["extrinsics"]["marks"] for c in report["cameras"]] == [int(np.isfinite(
        scene_point_survey(cams, rng=np.random.default_rng(0)).clicks[c.name]).all(axis=1).sum()) for c in cams]
    placed = load_calibration(out)
    for got, true in zip(placed, cams):
        assert np.rad2deg(geodesic_angle(got.R_CW, true.R_CW)) < 1.5
        assert np.linalg.norm(got.center_W - true.center_W) < 0.15
    assert load_calibration_metadata(out)["extrinsics"].startswith("scene survey")
    (tmp_path / "broken.toml").write_text("format = 'vimocap.survey'\nversion = 1\n")
    args = parser.parse_args(["calibrate", "cameras", "--images", str(tmp_path / "views" / "cam0"), "--board", "7x10",
                              "--square", "0.05", "--survey", str(tmp_path / "broken.toml"), "--out", str(tmp_path / "x.toml")])
    with pytest.raises(ValueError, match=r"broken\.toml: points"):
        args.func(args)
    assert not (tmp_path / "x.toml").exists()
