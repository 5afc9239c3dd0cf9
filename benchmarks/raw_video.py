"""Benchmark: the real Pose2Sim demo from its four raw videos and ``Calib.qca.txt`` only, through the
product's commands, each camera left out in turn.

1. a session of the raw videos, the Qualisys calibration and ``[sync]`` (the videos are
   synchronised); nothing else: no masks, no keypoints, no body model;
2. ``vimocap detect SESSION`` (MediaPipe: masks and keypoints, the subject check and the
   left/right swap fix; timed);
3. ``vimocap calibrate refine SESSION`` (the cameras' orientations from the detected keypoints);
4. per left-out camera: a session of the other three (the detected masks and keypoints, the
   refined calibration), ``vimocap track --mode video --keypoints 0.5`` (the subject fitted to the
   keypoints and masks), then ``vimocap evaluate RESULT --images-session EVAL`` where EVAL names
   the *independent* masks and keypoints of ``../shared/data/pose2sim_demo`` (made by its own
   script, not by vimocap): the silhouette IoU and the keypoint error in the left-out camera.

Prints one JSON object. ``python benchmarks/raw_video.py --out DIR [--left-out cam01 ...]
[--track-args "..."]``; the data folder defaults to ``../shared/data/pose2sim_demo``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import shlex
import time
from pathlib import Path

from vimocap.cli.main import main

REPO = Path(__file__).resolve().parents[1]
CAMS = ("cam01", "cam02", "cam03", "cam04")


def _data() -> Path:
    env = os.environ.get("VIMOCAP_SHARED_DATA")
    return (Path(env) if env else REPO.parent / "shared" / "data") / "pose2sim_demo"


def _toml(name: str, cams, data: Path, folder: Path, *, masks=None, keypoints=None, calibration=None) -> str:
    rel = os.path.relpath(data, folder)
    lines = ['format = "vimocap.session"', "version = 1", f'name = "{name}"', ""]
    for c in cams:
        lines += ["[[cameras]]", f'name = "{c}"', f'video = "{rel}/videos/{c}.mp4"',
                  f'calibration = "{rel}/calibration/Calib.qca.txt"', "fps = 60.0"]
        if masks:
            lines.append(f'masks = "{masks(c)}"')
        if keypoints:
            lines.append(f'keypoints = "{keypoints(c)}"')
        lines.append("")
    offs = ", ".join(f"{c} = 0.0" for c in cams)
    lines += ["[sync]", f'reference = "{cams[0]}"', f"camera_offsets = {{ {offs} }}",
              'method = "the videos are synchronised"', ""]
    if calibration:
        lines += ["[calibration]", f'cameras = "{calibration}"', 'method = "vimocap calibrate refine"', ""]
    return "\n".join(lines)


def _run(argv: list[str]) -> tuple[int, str, float]:
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    return rc, buf.getvalue(), time.perf_counter() - t0


def main_(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="work folder (created; must not exist)")
    ap.add_argument("--data", default=str(_data()))
    ap.add_argument("--left-out", nargs="+", default=list(CAMS))
    ap.add_argument("--track-args", default="", help="extra 'vimocap track' options")
    args = ap.parse_args(argv)
    data, out = Path(args.data).resolve(), Path(args.out).resolve()
    out.mkdir(parents=True)
    raw = out / "raw"
    raw.mkdir()
    (raw / "session.toml").write_text(_toml("p2s-raw", CAMS, data, raw))
    report: dict = {"machine": {"platform": platform.platform(), "cores": os.cpu_count()}, "date": time.strftime("%F")}
    rc, text, sec = _run(["detect", str(raw), "--no-progress"])
    assert rc == 0, text
    report["detect"] = {"seconds": round(sec, 1), "frames_per_s": round(400 / sec, 2), "log": text.strip()}
    rc, text, sec = _run(["calibrate", "refine", str(raw), "--json"])
    assert rc == 0, text
    report["refine"] = {"seconds": round(sec, 1), "result": json.loads(text)}
    refined = raw / "calibration" / "refined.toml"
    ev = out / "eval"
    ev.mkdir()
    (ev / "session.toml").write_text(_toml(
        "p2s-eval", CAMS, data, ev, masks=lambda c: f"{os.path.relpath(data, ev)}/masks/{c}",
        keypoints=lambda c: f"{os.path.relpath(data, ev)}/keypoints/{c}.json",
        calibration=os.path.relpath(refined, ev)))
    runs = {}
    for lo in args.left_out:
        s = out / f"without-{lo}"
        s.mkdir()
        cams = [c for c in CAMS if c != lo]
        (s / "session.toml").write_text(_toml(
            f"p2s-without-{lo}", cams, data, s, masks=lambda c: f"../raw/masks/{c}",
            keypoints=lambda c: f"../raw/keypoints/{c}.json", calibration=os.path.relpath(refined, s)))
        res = out / f"result-without-{lo}"
        rc, text, sec = _run(["track", str(s), "--mode", "video", "--keypoints", "0.5", "--out", str(res),
                              "--no-progress", *shlex.split(args.track_args)])
        assert rc == 0, text
        rc, etext, _ = _run(["evaluate", str(res), "--images-session", str(ev), "--json"])
        assert rc == 0, etext
        e = json.loads(etext)
        runs[lo] = {"track_seconds": round(sec, 1), "track": text.strip(), "evaluate": e}
        print(json.dumps({lo: runs[lo]["evaluate"].get("images", runs[lo]["evaluate"])}, default=str)[:2000],
              flush=True)
    report["left_out"] = runs
    print(json.dumps(report, default=str))


if __name__ == "__main__":
    main_()
