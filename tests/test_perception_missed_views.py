"""``vimocap detect``'s search for the subject in a view whose detector found nobody: a crop around
where the other views see the subject (vimocap.stages.detect._find_missed), with a fake detector
that misses the person in the whole frame of one view, and MediaPipe itself on a person too small
for its whole-frame detector."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_perception_imu_subject import _close, _detect, _Scene, _written  # noqa: E402

MISSED_ROWS = range(60, 80)  # reference frames 60-79: the detector finds nobody in cam1's whole frame


class _MissedScene(_Scene):
    """Person A in every frame; in ``cam``'s whole frame at ``MISSED_ROWS`` the fake detector finds
    nobody, and in a crop of it finds ``crop_sees``: A (the subject), B (someone else: A upside down,
    1 m aside) or nobody. Crops are located in the frame by their pixels (the fake is given only the
    crop, as MediaPipe is)."""

    def __init__(self, folder, cam: str, crop_sees: str | None):
        super().__init__(folder, MISSED_ROWS)
        self.missed = {n: (self.b_frames[n] if n == cam else set()) for n in self.b_frames}
        self.b_frames = {n: set() for n in self.b_frames}
        self.crop_sees = crop_sees
        self.crops: list[tuple[str, int]] = []

    def detector(self):
        scene = self
        base = super().detector()
        from vimocap.perception.mediapipe_pose import PoseDetection

        class FakePose(base):  # type: ignore[misc, valid-type]
            def detect(self, image):
                cam, f, original = scene.current["cam"], scene.current["frame"], scene.current["image"]
                nobody = np.full((33, 3), np.nan)
                nobody[:, 2] = 0
                if image.shape == original.shape:
                    if f in scene.missed[cam]:
                        return PoseDetection(nobody, np.zeros(image.shape[:2], np.float32))
                    return super().detect(image)
                scene.crops.append((cam, f))
                if scene.crop_sees is None:
                    return PoseDetection(nobody, np.zeros(image.shape[:2], np.float32))
                res = cv2.matchTemplate(original, np.ascontiguousarray(image), cv2.TM_SQDIFF)
                x0, y0 = cv2.minMaxLoc(res)[2]
                kp = (scene.A if scene.crop_sees == "A" else scene.B)[cam][f].copy()
                kp[:, :2] -= (x0, y0)  # the crop's own pixels
                h, w = image.shape[:2]
                prob = np.zeros((h, w), np.float32)
                ok = np.isfinite(kp[:, 0]) & (kp[:, 2] > 0)
                lo = np.clip(np.floor(kp[ok, :2].min(axis=0)) - 2, 0, None).astype(int)
                hi = np.ceil(kp[ok, :2].max(axis=0) + 3).astype(int)
                prob[lo[1]:hi[1], lo[0]:hi[0]] = 1.0
                return PoseDetection(kp, prob)

        return FakePose


@pytest.mark.parametrize("crop_sees, find_missed", [("A", True), ("B", True), (None, True), ("A", False)])
def test_a_view_that_found_nobody_is_detected_again_where_the_others_see_the_subject(imu_session, tmp_path,
                                                                                   monkeypatch, crop_sees,
                                                                                   find_missed):
    from vimocap.session.io import load_session
    from vimocap.stages.detect import DetectConfig
    from vimocap.vision.observations import read_mask

    folder = tmp_path / "s"
    shutil.copytree(imu_session, folder)
    scene = _MissedScene(folder, "cam1", crop_sees)
    cfg = DetectConfig(detector="mediapipe", workers=1, imu_disagreement_deg=None, find_missed=find_missed)
    rep = _detect(monkeypatch, folder, scene, cfg)
    meta = load_session(folder).metadata["detection"]
    missed = sorted(scene.missed["cam1"])
    assert len(missed) == len(MISSED_ROWS)
    for cam in rep.cameras:
        got = _written(folder, cam.name)
        rest = np.setdiff1d(np.arange(len(got)), missed if cam.name == "cam1" else [])
        assert _close(got[rest], scene.A[cam.name][rest])  # A where the whole frame had A
        if cam.name != "cam1":
            assert cam.found_frames == [] and meta[cam.name]["found_frames"] == 0
            continue
        # crops were tried exactly where the whole frame missed, and only with the search on
        assert sorted({f for c, f in scene.crops if c == "cam1"}) == (missed if find_missed else [])
        assert meta["cam1"]["find_missed"] is find_missed
        if crop_sees == "A" and find_missed:
            assert _close(got[missed], scene.A["cam1"][missed])  # the crop's keypoints in the frame's pixels
            assert cam.found_frames == missed and meta["cam1"]["found_frames"] == len(missed)
            assert not set(missed) & set(cam.missed_frames)
            assert cam.detected == cam.frames - len(cam.missed_frames)
            f = missed[len(missed) // 2]
            mask = read_mask(folder / "masks" / "cam1" / f"{f:06d}.png") > 0
            a = scene.A["cam1"][f]
            pts = np.rint(a[np.isfinite(a[:, 0]) & (a[:, 2] > 0), :2]).astype(int)
            pts = pts[(pts >= 0).all(axis=1) & (pts[:, 0] < 160) & (pts[:, 1] < 120)]
            assert len(pts) >= 6 and mask[pts[:, 1], pts[:, 0]].mean() > 0.9  # the crop's mask, at A
        else:  # someone else in the crop (refused: not where the others see the subject), nobody, or no search
            assert np.isnan(got[missed, :, :2]).all()
            assert cam.found_frames == [] and meta["cam1"]["found_frames"] == 0
            assert set(missed) <= set(cam.missed_frames)


def test_detect_config_refuses_a_find_missed_that_is_not_a_bool():
    from vimocap.stages.detect import DetectConfig

    with pytest.raises(ValueError, match="find_missed"):
        DetectConfig(find_missed="yes")


def test_mediapipe_misses_a_small_person_in_the_whole_frame_and_finds_them_in_a_crop(tmp_path):
    """The premise, with MediaPipe itself: a rendered person shrunk to a fifth of the frame's height
    (70 px of 360) is not found in the whole frame (its detector sees the frame at 224 px); in the
    crop around them, the keypoints come back in the frame's pixels where the full-size person's are,
    scaled (1.1-1.4 px on three frames when this was written), and the mask with them (IoU 0.89-0.90)."""
    from vimocap.perception.mediapipe_pose import DetectorUnavailable, MediaPipePose, check_models
    from vimocap.stages.detect import _crop_detect
    from vimocap.synth import SynthConfig, synthesize
    from vimocap.vision.observations import read_video_frames

    try:
        check_models()
    except DetectorUnavailable as exc:
        pytest.skip(f"MediaPipe is not installed here ({exc})")
    folder = tmp_path / "s"
    synthesize(SynthConfig(duration=1.8, cameras=1, width=640, height=360, seed=3, body="human"), folder,
               progress=False)
    frame = next(f for n, f in enumerate(read_video_frames(folder / "videos" / "cam0.mp4")) if n == 10)
    with MediaPipePose(static=True) as det:
        big = det.detect(frame)
        assert big.found  # the person at the renderer's size
        s = 0.4
        small = cv2.resize(frame, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        canvas = np.full_like(frame, 128)
        y0, x0 = 360 - small.shape[0] - 10, 200
        canvas[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small
        assert not det.detect(canvas).found  # the premise: too small for the whole-frame detector
        want = big.keypoints[:, :2] * s + (x0, y0)  # (OpenCV pixel centres: the scale's half-pixel shift is < 0.3 px)
        sure = big.keypoints[:, 2] > 0.5
        lo, hi = want[sure].min(axis=0), want[sure].max(axis=0)
        kp, prob = _crop_detect(det, canvas, lo, hi, 0.25)
    assert kp is not None and prob.shape == canvas.shape[:2]
    both = sure & (kp[:, 2] > 0.5)
    assert both.sum() >= 15
    assert np.median(np.linalg.norm(kp[both, :2] - want[both], axis=1)) < 3.0
    person = cv2.resize((big.probability > 0.5).astype(np.uint8), (small.shape[1], small.shape[0]),
                        interpolation=cv2.INTER_NEAREST) > 0
    truth = np.zeros(canvas.shape[:2], bool)
    truth[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = person
    found = prob > 0.5
    assert (found & truth).sum() / (found | truth).sum() > 0.8


def test_the_frames_to_detect_again_are_read_in_order_and_the_video_no_further(monkeypatch):
    import vimocap.stages.detect as det

    read = []

    def frames(video):
        for f in range(100):
            read.append(f)
            yield np.full((2, 2, 3), f, np.uint8)

    monkeypatch.setattr(det, "read_video_frames", frames)
    got = [(f, int(img[0, 0, 0])) for f, img in det._frames_of("v.mp4", {40: "x", 7: "y", 12: "z"})]
    assert got == [(7, 7), (12, 12), (40, 40)]
    assert read == list(range(41))  # nothing decoded after the last wanted frame
    assert list(det._frames_of("v.mp4", {})) == []
