"""Benchmark: ``vimocap detect`` on the real Pose2Sim demo (4 cameras, 1080/1088 x 1920, 100 frames
each) against MediaPipe called directly on the same frames, in one run, the machine's cores in use.

- ``direct``: per camera, a worker process decodes the video (OpenCV), converts each frame to RGB
  and calls ``mediapipe.solutions.pose.Pose(model_complexity=1, enable_segmentation=True).process``,
  reading its landmarks and segmentation mask as arrays; nothing is kept or written. The cameras run in as many processes as ``vimocap detect`` uses.
- ``vimocap``: :func:`vimocap.stages.detect.detect_session` into a fresh session:
  the same decoding and detector, plus masks (threshold, centred smoothing, the subject's blobs),
  PNG and state writes, the cross-camera subject check and swap fix, the keypoint files and the
  session.toml update.

Prints one JSON object: frames/s of each (all cameras together, and per core), and the
wrapper's cost over the direct calls. ``python benchmarks/detect.py [--repeat 1]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CAMS = ("cam01", "cam02", "cam03", "cam04")


def _data() -> Path:
    env = os.environ.get("VIMOCAP_SHARED_DATA")
    return (Path(env) if env else REPO.parent / "shared" / "data") / "pose2sim_demo"


def _direct(video: str) -> int:
    os.environ.setdefault("GLOG_minloglevel", "2")
    import cv2
    import mediapipe

    n = 0
    with mediapipe.solutions.pose.Pose(static_image_mode=False, model_complexity=1, enable_segmentation=True,
                                       smooth_segmentation=False) as pose:
        cap = cv2.VideoCapture(video)
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            res = pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            if res.pose_landmarks is not None:  # the outputs as arrays, as any user of the detector reads them
                [(p.x, p.y, p.visibility) for p in res.pose_landmarks.landmark]
                res.segmentation_mask.copy()
            n += 1
        cap.release()
    return n


def _session(folder: Path, data: Path) -> None:
    lines = ['format = "vimocap.session"', "version = 1", 'name = "p2s-detect-bench"', ""]
    for c in CAMS:
        lines += ["[[cameras]]", f'name = "{c}"', f'video = "{data}/videos/{c}.mp4"',
                  f'calibration = "{data}/calibration/Calib.qca.txt"', "fps = 60.0", ""]
    offs = ", ".join(f"{c} = 0.0" for c in CAMS)
    lines += ["[sync]", 'reference = "cam01"', f"camera_offsets = {{ {offs} }}", 'method = "synchronised"', ""]
    (folder / "session.toml").write_text("\n".join(lines))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(_data()))
    ap.add_argument("--repeat", type=int, default=1, help="runs of each, interleaved; the best is reported")
    args = ap.parse_args(argv)
    from vimocap.stages.detect import DetectConfig, detect_session

    data = Path(args.data).resolve()
    cores = len(os.sched_getaffinity(0))
    workers = min(len(CAMS), cores)
    videos = [str(data / "videos" / f"{c}.mp4") for c in CAMS]
    direct: list[float] = []
    ours: list[float] = []
    stages: list[dict] = []
    frames = 0
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            frames = sum(pool.map(_direct, videos))
        direct.append(time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            _session(Path(tmp), data)
            t0 = time.perf_counter()
            rep = detect_session(tmp, DetectConfig(workers=workers), progress=False)
            ours.append(time.perf_counter() - t0)
            stages.append(rep.stage_seconds)
    d, o = min(direct), min(ours)
    print(json.dumps({
        "benchmark": "detect", "date": time.strftime("%F"), "machine": platform.platform(), "cores": cores,
        "workers": workers, "frames": frames, "image": "1080/1088 x 1920",
        "direct": {"seconds": round(d, 2), "fps": round(frames / d, 2), "fps_per_core": round(frames / d / cores, 2),
                   "runs_s": [round(x, 2) for x in direct]},
        "vimocap": {"seconds": round(o, 2), "fps": round(frames / o, 2), "fps_per_core": round(frames / o / cores, 2),
                    "runs_s": [round(x, 2) for x in ours], "stages_s": stages[int(np.argmin(ours))]},
        "wrapper_cost": round(o / d - 1.0, 3),
    }))


if __name__ == "__main__":
    main()
