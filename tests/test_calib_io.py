"""Calibration files: round trips, malformed files, atomic writes, and the real Qualisys calibration."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from vimocap.geometry import exp_so3
from vimocap.vision import Camera, intrinsic_matrix, triangulate
from vimocap.vision import calib_io
from vimocap.vision.calib_io import (
    load_calibration,
    load_calibration_metadata,
    opencv_pose_to_qualisys,
    qualisys_pose_to_opencv,
    read_calibration,
    read_opencv_calibration,
    read_pose2sim_toml,
    read_qualisys_qca,
    save_calibration,
    write_opencv_calibration,
    write_pose2sim_toml,
)


def _cameras() -> list[Camera]:
    rng = np.random.default_rng(0)
    return [
        Camera("cam01", 1088, 1920, intrinsic_matrix(1681.2448, 1681.0754, 532.97, 948.13),
               [-0.046183, 0.139983, 0.000608, 0.00069, 0.0], exp_so3(rng.normal(size=3)), rng.normal(size=3), 60.0),
        Camera("side cam", 640, 480, intrinsic_matrix(500.0, 501.0, 319.5, 239.5),
               [0.3, -0.1, 0.001, -0.0005, 0.02, 0.4, -0.05, 0.01], exp_so3(rng.normal(size=3)), rng.normal(size=3)),
    ]


def _same(a: list[Camera], b: list[Camera], atol: float = 0.0) -> bool:
    return len(a) == len(b) and all(x.is_close(y, atol=atol) for x, y in zip(a, b))


# ---------------------------------------------------------------------------- round trips
def test_vimocap_toml_round_trip_is_exact(tmp_path):
    path = tmp_path / "calib.toml"
    meta = {"source": "test", "rms_px": {"cam01": 0.21}, "views": np.array([1, 2])}
    assert save_calibration(path, _cameras(), metadata=meta) == path
    back = load_calibration(path)
    assert _same(back, _cameras(), atol=0.0)  # repr floats: bit-identical
    assert back[0].fps == 60.0 and back[1].fps is None and back[1].dist.shape == (8,)
    assert load_calibration_metadata(path) == {"source": "test", "rms_px": {"cam01": 0.21}, "views": [1, 2]}
    text = path.read_text()
    assert text.startswith("# vimocap camera calibration.") and "x_C = R_CW @ x_W + t_CW" in text
    assert 'format = "vimocap.calibration"' in text and "[[cameras]]" in text
    assert read_calibration(path, fps=25.0)[1].fps == 25.0  # fills only missing fps
    assert read_calibration(path, fps=25.0)[0].fps == 60.0


def test_pose2sim_round_trip(tmp_path):
    cams = _cameras()
    path = tmp_path / "Calib.toml"
    write_pose2sim_toml(path, cams, error=0.5)
    back = read_pose2sim_toml(path, fps=60.0)
    back[1] = Camera(back[1].name, back[1].width, back[1].height, back[1].K, back[1].dist, back[1].R_CW, back[1].t_CW)
    assert _same(back, cams, atol=1e-12)  # the Rodrigues vector costs a few ulps
    import tomllib

    doc = tomllib.loads(path.read_text())
    assert doc["cam01"]["distortions"] == [-0.046183, 0.139983, 0.000608, 0.00069]  # 4 terms as Pose2Sim
    assert len(doc["side cam"]["distortions"]) == 8
    assert doc["metadata"] == {"adjusted": False, "error": 0.5}
    assert _same(read_calibration(path, fps=60.0)[:1], cams[:1], atol=1e-12)


def test_reads_pose2sim_written_text(tmp_path):
    # As Pose2Sim's own writer formats it (string concatenation, trailing-comma-free inline arrays).
    rvec = np.array([0.1, -0.2, 0.3])
    text = (
        "[cam_01]\nname = \"cam01\"\nsize = [ 1088.0, 1920.0]\n"
        "matrix = [ [ 1681.2, 0.0, 533.0], [ 0.0, 1681.1, 948.1], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ -0.046, 0.14, 0.0006, 0.0007]\n"
        f"rotation = [ {rvec[0]}, {rvec[1]}, {rvec[2]}]\ntranslation = [ 0.3, 0.9, 2.9]\nfisheye = false\n\n"
        "[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    path = tmp_path / "Calib.toml"
    path.write_text(text)
    (cam,) = read_pose2sim_toml(path)
    assert cam.name == "cam01" and cam.size == (1088, 1920)
    np.testing.assert_allclose(cam.R_CW, cv2.Rodrigues(rvec)[0])
    np.testing.assert_allclose(cam.t_CW, [0.3, 0.9, 2.9])


@pytest.mark.parametrize("ext", [".yml", ".yaml", ".xml", ".json"])
def test_opencv_filestorage_round_trip_is_exact(tmp_path, ext):
    path = tmp_path / f"calib{ext}"
    write_opencv_calibration(path, _cameras())
    assert _same(read_opencv_calibration(path), _cameras(), atol=0.0)
    assert _same(read_calibration(path), _cameras(), atol=0.0)


def test_opencv_sample_single_camera_file(tmp_path):
    path = tmp_path / "out_camera_data.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", intrinsic_matrix(500.0, 500.0, 320.0, 240.0))
    fs.write("distortion_coefficients", np.array([[0.1, -0.2, 0.0, 0.0, 0.05]]))
    fs.release()
    (cam,) = read_opencv_calibration(path, fps=30.0)
    assert cam.name == "out_camera_data" and cam.size == (640, 480) and cam.fps == 30.0
    np.testing.assert_allclose(cam.dist, [0.1, -0.2, 0.0, 0.0, 0.05])
    np.testing.assert_allclose(cam.center_W, 0.0)


# ---------------------------------------------------------------------------- atomic writes
def test_writes_are_atomic(tmp_path, monkeypatch):
    path = tmp_path / "calib.toml"
    save_calibration(path, _cameras())
    before = path.read_bytes()

    def boom(self, *a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(Path, "write_text", boom)
    with pytest.raises(OSError, match="disk full"):
        save_calibration(path, _cameras()[:1])
    monkeypatch.undo()
    assert path.read_bytes() == before  # the old file is untouched
    assert sorted(os.listdir(tmp_path)) == ["calib.toml"]  # and no temporary file is left behind
    write_opencv_calibration(tmp_path / "c.yml", _cameras())
    write_pose2sim_toml(tmp_path / "p.toml", _cameras())
    assert sorted(os.listdir(tmp_path)) == ["c.yml", "calib.toml", "p.toml"]
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "c.yml").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_writer_argument_errors(tmp_path):
    cams = _cameras()
    with pytest.raises(ValueError, match="unique"):
        save_calibration(tmp_path / "a.toml", [cams[0], cams[0]])
    with pytest.raises(ValueError, match="at least one camera"):
        save_calibration(tmp_path / "a.toml", [])
    with pytest.raises(ValueError, match="does not exist"):
        save_calibration(tmp_path / "missing" / "a.toml", cams)
    with pytest.raises(ValueError, match="extension"):
        write_opencv_calibration(tmp_path / "a.txt", cams)
    with pytest.raises(ValueError, match="null"):
        save_calibration(tmp_path / "a.toml", cams, metadata={"x": None})


# ---------------------------------------------------------------------------- malformed files
def _vimocap_text(tmp_path) -> str:
    save_calibration(tmp_path / "good.toml", _cameras()[:1])
    return (tmp_path / "good.toml").read_text()


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda s: s.replace('format = "vimocap.calibration"', 'format = "other"'), "'format'"),
        (lambda s: s.replace("version = 1", "version = 7"), "'version'"),
        (lambda s: s.replace("K = [", "KK = ["), "'K'"),
        (lambda s: s.replace("width = 1088", 'width = "1088"'), "'width'"),
        (lambda s: s.replace("t_CW = [", "t_CW = [1.0, "), "'t_CW'"),
        (lambda s: s.replace("    [0.0, 0.0, 1.0],\n", ""), "'K'"),
        (lambda s: s.replace("dist = [", "dist = [1.0, "), "'dist'"),  # 6 coefficients
        (lambda s: s.replace('name = "cam01"', "name = 3"), "'name'"),
        (lambda s: s.replace("[[cameras]]", "[[cams]]"), "'cameras'"),
        (lambda s: s + "\n" + s[s.index("[[cameras]]"):], "'name'"),  # duplicate camera
    ],
)
def test_malformed_vimocap_toml(tmp_path, edit, field):
    path = tmp_path / "bad.toml"
    path.write_text(edit(_vimocap_text(tmp_path)))
    with pytest.raises(ValueError) as exc:
        load_calibration(path)
    msg = str(exc.value)
    assert str(path) in msg and field in msg, msg


def test_malformed_rotation_and_syntax(tmp_path):
    text = _vimocap_text(tmp_path)
    path = tmp_path / "bad.toml"
    start = text.index("R_CW = [")
    end = text.index("],\n]", start) + 4
    path.write_text(text[:start] + "R_CW = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]" + text[end:])
    with pytest.raises(ValueError, match=r"bad\.toml.*cam01.*R_CW.*rotation"):
        load_calibration(path)
    path.write_text("format = \n")
    with pytest.raises(ValueError, match=r"bad\.toml: not valid TOML"):
        load_calibration(path)
    with pytest.raises(ValueError, match="cannot read"):
        load_calibration(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d["cam01"].pop("matrix"), "'matrix'"),
        (lambda d: d["cam01"].update(rotation=[0.1, 0.2]), "'rotation'"),
        (lambda d: d["cam01"].update(fisheye=True), "'fisheye'"),
        (lambda d: d["cam01"].update(size=[1088.5, 1920.0]), "'size'"),
        (lambda d: d["cam01"].update(distortions=["a", 0, 0, 0]), "'distortions'"),
    ],
)
def test_malformed_pose2sim(tmp_path, edit, field):
    import tomllib

    import tomli_w

    good = tmp_path / "Calib.toml"
    write_pose2sim_toml(good, _cameras()[:1])
    doc = tomllib.loads(good.read_text())
    edit(doc)
    bad = tmp_path / "bad_Calib.toml"
    bad.write_text(tomli_w.dumps(doc))
    with pytest.raises(ValueError) as exc:
        read_pose2sim_toml(bad)
    assert str(bad) in str(exc.value) and "[cam01]" in str(exc.value) and field in str(exc.value), str(exc.value)


def test_malformed_opencv(tmp_path):
    path = tmp_path / "c.yml"
    write_opencv_calibration(path, _cameras()[:1])
    text = path.read_text()
    bad = tmp_path / "bad.yml"
    bad.write_text(text.replace("camera_matrix", "camera_matrx"))
    with pytest.raises(ValueError, match=r"bad\.yml: camera_0 field 'camera_matrix': missing"):
        read_opencv_calibration(bad)
    bad.write_text(text.replace("camera_count: 1", "camera_count: 2"))
    with pytest.raises(ValueError, match=r"bad\.yml.*'camera_1': missing"):
        read_opencv_calibration(bad)
    bad.write_text("%YAML:1.0\n---\nfoo: 1\n")
    with pytest.raises(ValueError, match=r"bad\.yml: field 'camera_count': missing"):
        read_opencv_calibration(bad)
    bad.write_text("this: is: not: yaml: [\n")
    with pytest.raises(ValueError, match=r"bad\.yml: not a readable OpenCV FileStorage"):
        read_opencv_calibration(bad)


def _qca(shared_data) -> Path:
    return shared_data / "pose2sim_demo" / "calibration" / "Calib.qca.txt"


def _qca_text(cameras: list[Camera]) -> str:
    """A Qualisys calibration in the layout of the demo's Calib.qca.txt (attribute names and units)."""
    out = ["<?xml version='1.0' encoding='ASCII'?>", '<calibration type="regular">', "  <cameras>"]
    for c in cameras:
        M, pos = opencv_pose_to_qualisys(c.R_CW, c.t_CW)
        M, pos = M.tolist(), pos.tolist()  # Python floats: repr without numpy's wrapper
        r = " ".join(f'r{i + 1}{j + 1}="{M[i][j]!r}"' for i in range(3) for j in range(3))
        k1, k2, p1, p2, k3 = c.dist[:5].tolist()
        fov = f'bottom="{c.height - 1}" left="0" right="{c.width - 1}" top="0"'
        out += [
            f'    <camera active="1" avg-residual="0.4" model="none" serial="{c.name}" viewrotation="0">',
            f"      <fov_marker {fov}/>",
            f"      <fov_video {fov}/>",
            f'      <transform {r} x="{pos[0]!r}" y="{pos[1]!r}" z="{pos[2]!r}"/>',
            f'      <intrinsic centerPointU="{c.cx * 64!r}" centerPointV="{c.cy * 64!r}" focalLengthU="{c.fx * 64!r}" '
            f'focalLengthV="{c.fy * 64!r}" radialDistortion1="{k1!r}" radialDistortion2="{k2!r}" '
            f'radialDistortion3="{k3!r}" sensorMaxU="{(c.width - 1) * 64}" sensorMaxV="{(c.height - 1) * 64}" '
            f'skew="0.000000" tangentalDistortion1="{p1!r}" tangentalDistortion2="{p2!r}"/>',
            "    </camera>",
        ]
    return "\n".join(out + ["  </cameras>", "</calibration>", ""])


def test_qualisys_reader_round_trip(tmp_path):
    cams = [c for c in _cameras() if c.dist.size == 5]
    path = tmp_path / "Calib.qca.txt"
    path.write_text(_qca_text(cams))
    back = read_qualisys_qca(path, fps=60.0)
    assert _same(back, cams, atol=1e-9)
    assert _same(read_calibration(path, fps=60.0), cams, atol=1e-9)
    xml = tmp_path / "calib.xml"  # an .xml with a <calibration> root is Qualisys too
    xml.write_text(_qca_text(cams))
    assert _same(read_calibration(xml, fps=60.0), cams, atol=1e-9)


@pytest.mark.parametrize(
    "old, new, field",
    [
        ('focalLengthU="', 'focalLengthX="', "'focalLengthU': missing"),
        ('centerPointV="', 'centerPointV="abc', "'centerPointV': expected a number"),
        ('r22="', 'r22="nan" r0="', "'r22': expected a finite number"),
        ("<fov_video ", "<fov_other ", "<fov_video>: missing"),
        ('skew="0.000000"', 'skew="0.5"', "'skew'"),
        ('serial="cam01"', 'serial="cam02"', "unique"),
        ("</calibration>", "", "not valid XML"),
    ],
)
def test_malformed_qualisys(tmp_path, old, new, field):
    c = _cameras()[0]
    text = _qca_text([c, dataclasses.replace(c, name="cam02")])
    assert old in text
    bad = tmp_path / "bad.qca.txt"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ValueError) as exc:
        read_qualisys_qca(bad)
    assert str(bad) in str(exc.value) and field in str(exc.value), str(exc.value)


def test_unknown_extension(tmp_path):
    p = tmp_path / "calib.ini"
    p.write_text("x")
    with pytest.raises(ValueError, match="unknown calibration format"):
        read_calibration(p)


# ---------------------------------------------------------------------------- Qualisys conventions
def test_qualisys_pose_conversion_inverse_and_axes():
    rng = np.random.default_rng(5)
    M = exp_so3(rng.normal(size=3))
    pos = rng.normal(size=3) * 1000
    R_CW, t_CW = qualisys_pose_to_opencv(M, pos)
    np.testing.assert_allclose(-R_CW.T @ t_CW, pos / 1000)  # the position is the camera centre, mm -> m
    # OpenCV right = Qualisys x, OpenCV down = -Qualisys y, OpenCV forward = -Qualisys z (rows = axes in W).
    np.testing.assert_allclose(R_CW, np.stack([M[0], -M[1], -M[2]]))
    M2, pos2 = opencv_pose_to_qualisys(R_CW, t_CW)
    np.testing.assert_allclose(M2, M, atol=1e-15)
    np.testing.assert_allclose(pos2, pos, rtol=1e-12)
    assert calib_io.QUALISYS_SUBPIXELS == 64


def _pose2sim_qca_convert(M, pos_mm):
    """Pose2Sim 0.10's calib_qca_fun, restated: read by columns, invert the pose, half turn about x."""
    R = M.T  # "by-column to by-line"
    T = pos_mm / 1000
    r, t = R.T, -R.T @ T  # world_to_camera_persp
    Rx = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1.0]])  # rotate_cam(ang_x=pi)
    return Rx @ r, Rx @ t


def test_real_qca_reads_as_documented(shared_data):
    import xml.etree.ElementTree as ET

    cams = read_qualisys_qca(_qca(shared_data), fps=60.0)
    assert [c.name for c in cams] == ["cam01", "cam02", "cam03", "cam04"]
    root = ET.parse(_qca(shared_data)).getroot()
    for cam, el in zip(cams, root.findall("cameras/camera")):
        assert cam.size == (1088, 1920) and cam.fps == 60.0  # fov_video 0..1087 x 0..1919 for all four
        intr = el.find("intrinsic")
        np.testing.assert_allclose([cam.fx, cam.fy, cam.cx, cam.cy],
                                   [float(intr.get(k)) / 64 for k in ("focalLengthU", "focalLengthV", "centerPointU",
                                                                       "centerPointV")])
        np.testing.assert_allclose(cam.dist[:2], [float(intr.get("radialDistortion1")),
                                                  float(intr.get("radialDistortion2"))])
        tr = el.find("transform")
        M = np.array([[float(tr.get(f"r{a}{b}")) for b in "123"] for a in "123"])
        pos = np.array([float(tr.get(k)) for k in "xyz"])
        R_ref, t_ref = _pose2sim_qca_convert(M, pos)  # same pose as Pose2Sim's converter
        np.testing.assert_allclose(cam.R_CW, R_ref, atol=1e-12)
        np.testing.assert_allclose(cam.t_CW, t_ref, atol=1e-12)
        # Cameras stand 1.6-2.2 m above the floor, look down a little and towards the capture volume.
        c = cam.center_W
        assert 1.6 < c[2] < 2.2 and -0.6 < cam.optical_axis_W[2] < 0.0
        assert cam.optical_axis_W @ (-c / np.linalg.norm(c)) > 0.9
        assert cam.R_WC[2, 1] < -0.8  # image "down" is world -Z (portrait images, Z-up world)


def test_real_qca_world_origin_is_one_floor_point_in_all_views(shared_data):
    cams = read_qualisys_qca(_qca(shared_data))
    uv = np.stack([c.project(np.zeros(3)) for c in cams])
    assert all(c.in_image(p, margin=50) for c, p in zip(cams, uv))
    np.testing.assert_allclose(triangulate(cams, uv[None])[0], 0.0, atol=1e-3)  # within 1 mm
    for cam, p in zip(cams, uv):  # each view's ray through that pixel meets the floor z = 0 at the origin
        ray = cam.rays_W(p)
        s = -cam.center_W[2] / ray[2]
        np.testing.assert_allclose(cam.center_W + s * ray, 0.0, atol=1e-3)


def _largest_blob(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _n, lab, stats, cent = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8))
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == big, cent[big]


def test_real_masks_and_keypoints_agree_with_qualisys_geometry(shared_data):
    demo = shared_data / "pose2sim_demo"
    cams = read_qualisys_qca(_qca(shared_data))
    # The transposed reading of <transform> (the classic mistake), for contrast.
    wrong = []
    import xml.etree.ElementTree as ET

    for cam, el in zip(cams, ET.parse(_qca(shared_data)).getroot().findall("cameras/camera")):
        tr = el.find("transform")
        M = np.array([[float(tr.get(f"r{a}{b}")) for b in "123"] for a in "123"])
        wrong.append(cam.with_pose(*qualisys_pose_to_opencv(M.T, [float(tr.get(k)) for k in "xyz"])))
    for frame in (0, 50, 99):
        blobs = [_largest_blob(cv2.imread(str(demo / "masks" / f"cam0{k}" / f"{frame:06d}.png"), 0)) for k in range(1, 5)]
        cents = np.array([c for _, c in blobs])
        X = triangulate(cams, cents[None])[0]
        assert 0.7 < X[2] < 1.3 and np.hypot(X[0], X[1]) < 2.0  # the body centre, about 1 m above the floor
        rep = np.array([c.project(X) for c in cams])
        err = np.linalg.norm(rep - cents, axis=1)
        assert err.max() < 30.0, err  # silhouette centroids are not exact projections of one point
        for (mask, _), p in zip(blobs, rep):
            assert mask[int(round(p[1])), int(round(p[0]))]  # ... but land inside every person mask
        # The person's lowest mask pixel in each view back-projects to the floor near the body centre.
        for cam, (mask, _) in zip(cams, blobs):
            v, u = np.argwhere(mask)[np.argmax(np.argwhere(mask)[:, 0])]
            ray = cam.rays_W(np.array([u, v], float))
            foot = cam.center_W + (-cam.center_W[2] / ray[2]) * ray
            assert np.hypot(*(foot[:2] - X[:2])) < 0.6
        Xw = triangulate(wrong, cents[None])[0]
        err_wrong = np.linalg.norm(np.array([c.project(Xw) for c in wrong]) - cents, axis=1)
        assert err_wrong.min() > 150.0
    # MediaPipe heels and toes triangulate onto the floor plane z = 0.
    kp = [json.loads((demo / "keypoints" / f"cam0{k}.json").read_text()) for k in range(1, 5)]
    feet = [29, 30, 31, 32]
    zmin = []
    for frame in range(0, 100, 10):
        uv = np.array([[kp[c]["frames"][frame]["keypoints"][j][:2] for c in range(4)] for j in feet])
        zmin.append(triangulate(cams, uv)[:, 2].min())
    assert -0.05 < min(zmin) < 0.12 and max(zmin) < 0.25, zmin
