"""``vimocap report``: the self-contained HTML report of a result (and a comparison), read back as
HTML and, where Debian's ``chromium`` is installed, rendered by headless Chromium and checked on the
screenshot."""

from __future__ import annotations

import argparse
import base64
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from vimocap.report import DEFAULT_NAME, ReportConfig, build_report, write_report
from vimocap.results import build_result, load_result, save_result, truth_result
from vimocap.session import load_session, update_calibration, update_sync
from vimocap.session.format import CalibrationResults, SyncResults
from vimocap.synth import SynthConfig, synthesize

SECTIONS = ("summary", "sync", "calibration", "validation", "images", "joints", "angles", "overlays")
C0_BGR = (180, 119, 31)  # matplotlib's C0 (#1f77b4): the primary result's lines and bars
C1_BGR = (14, 127, 255)  # C1 (#ff7f0e): the comparison


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict:
    """A small synthetic session with [sync] (the true offsets, with confidences) and [calibration],
    its ground truth as a 'hybrid' result and a drifting copy as a 'video' result."""
    root = tmp_path_factory.mktemp("report")
    session = synthesize(SynthConfig(body="capsules", duration=2.4, cameras=2, width=160, height=96, fps=25.0, seed=3),
                         root / "session", progress=False)
    with np.load(session.path(session.ground_truth.arrays)) as z:
        offsets = {str(n): float(o) for n, o in zip(z["camera_names"], z["camera_offsets"])}
        imu_offset, R_WI = float(z["imu_offset"]), z["R_WI"]
    update_sync(session.folder, SyncResults(reference="cam0", camera_offsets=offsets, imu_offset=imu_offset,
                                            method="truth", details={"confidence": {"cam0": 151.5, "cam1": 87.25},
                                                                     "claps_audio": 1}))
    update_calibration(session.folder, CalibrationResults(
        R_WI=R_WI, method="truth", details={"heading_deg": 47.0, "heading_spread_deg": 0.75, "tilt_deg": 0.125,
                                            "R_BS_residuals": {"pelvis": {"rms_deg": 1.5, "median_deg": 1.25}}}))
    hybrid = save_result(truth_result(root / "session"), root / "hybrid")
    t = load_result(hybrid)
    s = load_session(t.session_path())
    drift = np.cumsum(np.random.default_rng(0).normal(0.0, 0.01, t.poses.shape), axis=0)
    video = build_result(t.model, t.poses + drift, t.times, t.arrays["frame_index"], session=t.session, mode="video",
                         sensor_names=t.arrays["sensor_names"], sensor_roles=t.arrays["sensor_roles"],
                         segments=[s.imu(str(n)).segment for n in t.arrays["sensor_names"]], R_BS=t.arrays["R_BS"],
                         R_WI=t.arrays["R_WI"], seconds=12.0, timings={"render": 5.0, "imu": 1.0},
                         details={"particles_x_layers": "100x5"})
    video = save_result(video, root / "video")
    report = write_report(video, compare=hybrid)
    return {"root": root, "session": root / "session", "hybrid": hybrid, "video": video, "report": report}


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.sections, self.images, self.links, self.tables, self.scripts = [], [], [], 0, []
        self._script = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a.get("id"))
        if tag == "img":
            self.images.append(a)
        if tag == "table":
            self.tables += 1
        if tag == "script":
            self._script = a
        for key in ("src", "href"):
            if key in a and tag != "img":
                self.links.append(a[key])

    def handle_data(self, d):
        if self._script is not None:
            self.scripts.append((self._script, d))
            self._script = None


def _parse(path: Path) -> tuple[str, _Page]:
    text = path.read_text(encoding="utf-8")
    p = _Page()
    p.feed(text)
    return text, p


def _report_data(page: _Page) -> dict:
    blobs = [d for a, d in page.scripts if a.get("id") == "report-data"]
    assert len(blobs) == 1
    return json.loads(blobs[0])


def test_report_is_one_self_contained_file_with_every_section(data):
    path = data["report"]
    assert path == data["video"] / DEFAULT_NAME and path.is_file()
    text, page = _parse(path)
    assert tuple(page.sections) == SECTIONS
    assert not page.links, "no external resources"
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", text)
    assert "<style>" in text and "<link" not in text
    pngs = [im for im in page.images if im["src"].startswith("data:image/png;base64,")]
    jpgs = [im for im in page.images if im["src"].startswith("data:image/jpeg;base64,")]
    assert len(pngs) + len(jpgs) == len(page.images)
    # plots: audio correlation, validation, silhouette IoU, MPJPE over time, per-joint bars, per-segment
    # bars, joint angles
    assert len(pngs) == 7 and len(jpgs) == 2  # one overlay strip per camera
    for im in page.images:
        img = cv2.imdecode(np.frombuffer(base64.b64decode(im["src"].split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape[0] > 50 and img.shape[1] > 100, im["alt"]
        assert img.std() > 5, f"{im['alt']}: a flat image"
    # the summary holds both results and the table rows asked for
    for s in ("video", "hybrid", "particles x layers", "100x5", "validation error mean", "validation error median",
              "validation error RMS", "MPJPE, mm", "PA-MPJPE, mm", "Timings"):
        assert s in text, s
    # sync: offsets with confidences, the IMU offset, the truth's; calibration: heading and residuals
    assert "151.5" in text and "87.2" in text and "IMU clock" in text and "true offset" in text
    assert "heading_spread_deg" in text and "R_BS residuals" in text and "rms_deg" in text
    d = _report_data(page)
    video, hybrid = d["results"]
    assert (video["label"], hybrid["label"]) == ("video", "hybrid")
    assert video["evaluation"]["mpjpe_mm"] > 10.0 and hybrid["evaluation"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert video["evaluation"]["validation_deg_mean"] > hybrid["evaluation"]["validation_deg_mean"] > 0.0
    # the image agreement: the truth covers its own masks (within the 160x96 masks' resampling), the
    # drifting copy less so
    assert hybrid["evaluation"]["silhouette_iou_mean"] > 0.75
    assert hybrid["evaluation"]["silhouette_iou_mean"] > video["evaluation"]["silhouette_iou_mean"] + 0.05
    assert "silhouette IoU mean" in text and "Image agreement" in text
    assert [o["camera"] for o in d["overlays"]] == ["cam0", "cam1"]
    assert all(len(o["frames"]) == 3 for o in d["overlays"])


def test_overlay_draws_the_model_where_the_mask_is(data):
    from vimocap.report.overlays import camera_frame_numbers, overlay_images, pick_frames
    from vimocap.session.io import load_cameras
    from vimocap.vision.observations import read_mask, read_video_frames

    r = load_result(data["hybrid"])
    s = load_session(r.session_path())
    tracked = pick_frames(r.frames, 2)
    ovs = overlay_images(s, load_cameras(s), [r], tracked, width=160)  # the videos' own width: no resizing
    numbers = camera_frame_numbers(s, r.times, r.arrays["frame_index"])
    assert [o.camera for o in ovs] == ["cam0", "cam1"]
    for ov in ovs:
        assert ov.frames == tuple(int(f) for f in numbers[ov.camera][tracked])
        assert ov.image.shape == (96, 2 * 160 + 4, 3)
        n = ov.frames[0]
        frame = next(f for k, f in enumerate(read_video_frames(s.path(s.camera(ov.camera).video))) if k == n)
        changed = np.any(np.abs(ov.image[:, :160].astype(int) - frame) > 8, axis=-1)
        mask = read_mask(s.path(s.camera(ov.camera).masks) / f"{n:06d}.png") > 0  # the true silhouette
        near = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        below_label = np.zeros_like(mask)
        below_label[16:] = True
        assert mask.sum() > 100
        assert changed[mask].mean() > 0.9, ov.camera
        assert changed[~near & below_label].mean() < 0.01, ov.camera


def test_overlay_outlines_each_result_as_it_was_tracked(data, monkeypatch):
    """A RESULT tracked with the surface is outlined by its surface, not by capsules: the masks the
    overlay draws are the mesh's silhouettes (the evaluation's own renderer), a capsule RESULT's
    its capsules'."""
    import vimocap.report.overlays as overlays
    from vimocap.session.io import load_cameras
    from vimocap.vision.body_silhouettes import BodySilhouettes, result_shape
    from vimocap.vision.observations import fit_camera_to_image

    drawn = []
    draw = overlays._draw
    monkeypatch.setattr(overlays, "_draw", lambda frame, masks: (drawn.append((frame.shape, masks)), draw(frame, masks))[1])
    r = load_result(data["hybrid"])
    mesh = r.with_arrays(config={**r.config, "tracker": {**dict(r.config.get("tracker", {})), "shape": "mesh"}})
    assert (result_shape(r.config), result_shape(mesh.config)) == ("capsules", "mesh")
    s = load_session(r.session_path())
    cams = load_cameras(s)
    i = int(overlays.pick_frames(r.frames, 1)[0])
    for result, shape in ((mesh, "mesh"), (r, "capsules")):
        drawn.clear()
        overlays.overlay_images(s, cams[:1], [result], [i], width=160)
        (shape_hw, masks), = drawn
        fitted = fit_camera_to_image(cams[0], shape_hw[1::-1])
        want = {k: BodySilhouettes(result.model, k)([fitted], result.poses[i:i + 1])[0, 0] for k in ("mesh", "capsules")}
        assert want["mesh"].sum() > 100 and np.sum(want["mesh"] != want["capsules"]) > 50  # the check can fail
        assert len(masks) == 1 and np.array_equal(masks[0], want[shape]), shape
    with pytest.raises(ValueError, match=r"tracker\.shape: expected one of"):
        result_shape({"tracker": {"shape": "spheres"}})


def test_cli_single_result(data, tmp_path, capsys):
    from vimocap.cli import report as cli

    parser = argparse.ArgumentParser()
    cli.add_parser(parser.add_subparsers())
    out = tmp_path / "sub" / "one.html"
    args = parser.parse_args(["report", str(data["hybrid"]), "--out", str(out), "--overlay-frames", "1",
                              "--no-audio"])
    assert args.func(args) == 0
    assert "wrote report" in capsys.readouterr().out
    text, page = _parse(out)
    assert tuple(page.sections) == SECTIONS
    d = _report_data(page)
    assert len(d["results"]) == 1 and all(len(o["frames"]) == 1 for o in d["overlays"])
    assert "Audio cross-correlation" not in text


def test_session_without_sync_still_reports(data, tmp_path):
    session = tmp_path / "session"
    shutil.copytree(data["session"], session)
    update_sync(session, None)
    res = save_result(truth_result(session), tmp_path / "res")
    text = build_report(res, config=ReportConfig(overlay_frames=0, audio=False))
    assert "no [sync] section" in text and "not evaluated" in text
    assert "MPJPE" in text


def test_bad_inputs(data, tmp_path):
    with pytest.raises(ValueError, match=r"expected an \.html file"):
        write_report(data["hybrid"], out=tmp_path / "r.pdf")
    with pytest.raises(ValueError, match="result file not found"):
        write_report(tmp_path / "nothing")
    with pytest.raises(ValueError, match="overlay_frames"):
        ReportConfig(overlay_frames=-1)
    with pytest.raises(ValueError, match="compare"):
        build_report(data["hybrid"], compare=3)


# ============================================================================ a real browser
def _screenshot(page: Path, png: Path, profile: Path) -> np.ndarray:
    cmd = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars",
           f"--user-data-dir={profile}", "--window-size=1280,2400", f"--screenshot={png}", page.resolve().as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=180)
    img = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[:2] == (2400, 1280)
    return img


def _color_pixels(img: np.ndarray, bgr, tol: int = 40) -> int:
    return int(np.all(np.abs(img.astype(np.int16) - np.array(bgr, np.int16)) <= tol, axis=-1).sum())


def _plots_shown(img: np.ndarray) -> bool:
    """The screenshot shows the plots: many pixels of the primary's plot colour, and the page is not
    blank (in the lower part too, where the plots are, below the summary)."""
    non_white = np.any(img < 235, axis=-1)
    return _color_pixels(img, C0_BGR) > 3000 and non_white[800:].mean() > 0.03


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="headless browser test needs Debian's 'chromium' on PATH (apt-get install -y chromium)")
def test_browser_shows_the_plots(data, tmp_path):
    img = _screenshot(data["report"], tmp_path / "report.png", tmp_path / "profile")
    assert _plots_shown(img)
    assert _color_pixels(img, C1_BGR) > 500  # the comparison's curves
    # the check fails on the same page with its images broken
    text = data["report"].read_text(encoding="utf-8")
    broken = re.sub(r'src="data:image/(png|jpeg);base64,[^"]*"', 'src="data:image/png;base64,AAAA"', text)
    assert broken != text
    (tmp_path / "broken.html").write_text(broken, encoding="utf-8")
    assert not _plots_shown(_screenshot(tmp_path / "broken.html", tmp_path / "broken.png", tmp_path / "profile"))


def test_the_report_reuses_a_current_evaluation_and_redoes_a_stale_one(data, tmp_path):
    from vimocap.evaluate.result_eval import (EVALUATION_FILE, evaluate_result, load_evaluation,
                                              write_evaluation)

    res = load_result(data["hybrid"])
    h = save_result(res, tmp_path / "h")
    assert load_evaluation(h) is None  # none kept yet
    ev = evaluate_result(h)
    # a marked copy: the report shows it only if it reads the kept evaluation instead of evaluating
    write_evaluation(h, {**ev, "mpjpe_mm": 12345.0})
    assert load_evaluation(h)["mpjpe_mm"] == 12345.0
    assert load_evaluation(h, images=False) is None  # made with the image agreement, asked without
    page = _parse(write_report(h, config=ReportConfig(overlay_frames=0, audio=False)))[1]
    assert _report_data(page)["results"][0]["evaluation"]["mpjpe_mm"] == 12345.0
    # the result changes: the kept evaluation is stale and the report evaluates again
    moved = build_result(res.model, res.poses + 0.01, res.times, res.arrays["frame_index"], session=res.session,
                         mode=res.mode, sensor_names=res.arrays["sensor_names"],
                         sensor_roles=res.arrays["sensor_roles"],
                         segments=[load_session(res.session_path()).imu(str(n)).segment
                                   for n in res.arrays["sensor_names"]],
                         R_BS=res.arrays["R_BS"], R_WI=res.arrays["R_WI"])
    save_result(moved, h)
    assert load_evaluation(h) is None
    page = _parse(write_report(h, config=ReportConfig(overlay_frames=0, audio=False)))[1]
    assert 0.0 < _report_data(page)["results"][0]["evaluation"]["mpjpe_mm"] < 1000.0
    # an unreadable or source-less file is not reused
    (h / EVALUATION_FILE).write_text("{not json")
    assert load_evaluation(h) is None
    (h / EVALUATION_FILE).write_text('{"mpjpe_mm": 1.0}')
    assert load_evaluation(h) is None
