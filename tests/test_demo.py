"""``vimocap demo``: the honest path (a rendered MakeHuman person, masks and keypoints detected, the
subject fitted, no ground truth reaching the tracker) and the capsule path that says its figures
rest on ground truth. Small sessions and particle budgets: what is checked is the wiring (which
stages ran, what the session named, what the summary says), and that the honest tracker follows
the person at all."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from vimocap.demo import DemoConfig, format_summary, run_demo
from vimocap.session.inputs import InputConfig
from vimocap.stages.track import TrackConfig
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import RefinementConfig, TrackerConfig

TINY_TRACK = TrackConfig(tracker=TrackerConfig(shape="mesh", annealing=AnnealingConfig(particles=24, layers=2),
                                               refine=RefinementConfig(particles=10, layers=2)),
                         inputs=InputConfig(step=2))
TINY = DemoConfig(duration=2.0, cameras=3, width=320, height=180, fps=25.0, max_offset=0.3, modes=("hybrid",),
                  track=TINY_TRACK)


def _mediapipe_or_skip():
    from vimocap.perception.mediapipe_pose import DetectorUnavailable
    from vimocap.stages.detect import resolve_detector

    try:
        resolve_detector("mediapipe")
    except DetectorUnavailable as exc:
        pytest.skip(f"the honest demo detects with MediaPipe, not installed here: {exc}")


@pytest.fixture(scope="module")
def honest(tmp_path_factory):
    _mediapipe_or_skip()
    out = tmp_path_factory.mktemp("demo") / "run"
    return out, run_demo(out, TINY, progress=False)


def test_the_demo_tracks_a_rendered_person_from_its_pixels(honest):
    out, summary = honest
    session = tomllib.loads((out / "session" / "session.toml").read_text(encoding="utf-8"))
    # the detector ran on the videos and the session names its masks, not the renderer's
    assert summary["stages"]["detect"]["ran"] and summary["detection"]["detector"] == "mediapipe"
    for cam in session["cameras"]:
        assert cam["masks"] == f"masks/{cam['name']}" and cam["keypoints"] == f"keypoints/{cam['name']}.json"
    assert "model" not in session["subject"] and session["subject"]["height"] > 1.0
    assert summary["inputs"]["honest"] and summary["inputs"]["excluded_from_shape_space"] == ["F2_average"]
    # the RESULT fitted the subject's surface itself, the rendered person left out of its shape space
    result = tomllib.loads((out / "result-hybrid" / "result.toml").read_text(encoding="utf-8"))
    assert result["config"]["tracker"]["shape"] == "mesh"
    assert result["config"]["shape_space_exclude"] == ["F2_average"]
    assert result["details"]["subject"]["method"] == "keypoints"
    # scored against the rendered body's own joints, with the joint-definition floor beside it
    m = summary["results"]["hybrid"]["mesh"]
    assert m["frames_scored"] == summary["results"]["hybrid"]["frames"] > 10
    assert {"l_knee", "r_elbow", "pelvis"} <= set(m["joints"])
    from vimocap.evaluate.mesh_eval import score_result_against_mesh

    direct = score_result_against_mesh(out / "result-hybrid")  # the evaluation's figure is the mesh scoring's
    assert m["mpjpe_mm"] == direct["mpjpe_mm"] and m["scaled_floor_mpjpe_mm"] == direct["scaled_floor_mpjpe_mm"]
    # a tracker that follows the person at all: well inside a body's size, even at this budget
    assert np.isfinite(m["mpjpe_mm"]) and m["mpjpe_mm"] < 150.0 and m["frames_over_150mm"] < m["frames_scored"] / 4
    assert 0.5 < summary["results"]["hybrid"]["silhouette_iou_mean"] <= 1.0
    # the report shows the same rig-scored figure as the summary
    html = (out / "result-hybrid" / "report.html").read_text(encoding="utf-8")
    assert "MPJPE, rendered body&#x27;s joints, mm" in html or "MPJPE, rendered body's joints, mm" in html
    assert f"{m['mpjpe_mm']:.1f}" in html
    text = format_summary(summary)
    assert "masks and keypoints detected (mediapipe)" in text and "joints shared with the rendered body's rig" in text
    row = next(ln for ln in text.splitlines() if ln.startswith("  hybrid "))
    assert f"{m['mpjpe_mm']:.1f} mm" in row  # the hybrid row shows the rig-scored MPJPE
    assert "detect" in text.splitlines()[-1]


def test_the_capsule_demo_says_its_figures_rest_on_ground_truth(tmp_path):
    cfg = dataclasses.replace(TINY, body="capsules", track=dataclasses.replace(
        TINY_TRACK, tracker=dataclasses.replace(TINY_TRACK.tracker, annealing=AnnealingConfig(particles=16, layers=2))))
    summary = run_demo(tmp_path / "caps", cfg, progress=False)
    assert not summary["inputs"]["honest"]
    assert "detect" not in summary["stages"]  # the renderer's masks are named: nothing to detect
    result = tomllib.loads((tmp_path / "caps" / "result-hybrid" / "result.toml").read_text(encoding="utf-8"))
    assert result["config"]["tracker"]["shape"] == "capsules"
    assert "not a result" in format_summary(summary)


def test_the_demo_says_what_to_install_before_writing_anything(tmp_path, monkeypatch):
    from vimocap.perception.mediapipe_pose import INSTALL_HINT, DetectorUnavailable
    from vimocap.stages import detect

    def missing(name):
        raise DetectorUnavailable(f"the MediaPipe detector is not installed: {INSTALL_HINT}")

    monkeypatch.setattr(detect, "resolve_detector", missing)
    with pytest.raises(DetectorUnavailable, match=r"\.\[detect\].*vimocap demo --body capsules"):
        run_demo(tmp_path / "never", TINY, progress=False)
    assert not (tmp_path / "never").exists()


def test_the_demo_refuses_a_folder_that_is_not_empty(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        run_demo(tmp_path / "x", dataclasses.replace(TINY, body="capsules"), progress=False)
    assert (tmp_path / "x" / "notes.txt").read_text() == "mine"
    with pytest.raises(ValueError, match="body"):
        DemoConfig(body="robot")
