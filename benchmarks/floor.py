"""Benchmark: the joint-definition floor and the scaled floor of ``--body human`` sessions (issue #20).

The floor is the clip skeleton's own joints (what posed the rendered mesh) scored against the
mesh rig's joints; the scaled floor the same skeleton scaled to the rendered person's size
(``vimocap.evaluate.mesh_eval.fit_floor_scale``). Both are properties of the session alone (its
ground truth), not of a tracker: this script renders the sessions of ``benchmarks/tracking.py
--body human`` with the same settings (the same ``SynthConfig``, seed 0) and scores the floors
on the frames that script tracks (every ``--step``-th reference frame), on the 20 mapped joints
and the twelve limb joints, in ``W`` and root-relative. No detection, no tracking. One JSON line
per session.

    python benchmarks/floor.py --person 1 --person 4:skirt --person 1:none:outdoor --duration 4 --width 640
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from vimocap.evaluate.mesh_eval import LIMB_JOINTS, load_mesh_truth, score_tracker_joints
from vimocap.synth import SynthConfig, synthesize

KEYS = ("mpjpe_mm", "offset_free_mpjpe_mm", "pa_mpjpe_mm")


def _floors(truth: dict, frames: np.ndarray, *, root_rel: bool, subset) -> dict:
    # the clip skeleton as the "tracker": its joints share the tracker's names and map
    s = score_tracker_joints(truth["clip"][frames], truth["clip_names"], truth, frames, root_rel=root_rel,
                             subset=subset)
    out = {"floor_scale": round(s["floor_scale"], 4), "frames_scored": s["floor_frames_scored"]}
    for k in KEYS:
        out[f"floor_{k}"] = round(float(s[f"floor_{k}"]), 1)
        out[f"scaled_floor_{k}"] = round(float(s[f"scaled_floor_{k}"]), 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--person", action="append", default=None,
                    help="INDEX[:GARMENT[:SCENE]] (repeatable; default 1, F2_average, no garment, the room)")
    ap.add_argument("--clip", default="walk")
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--step", type=int, default=2)
    ap.add_argument("--out", default=None, help="keep the sessions here (default: a temporary folder)")
    args = ap.parse_args()
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="vimocap-bench-floor-"))
    root.mkdir(parents=True, exist_ok=True)
    for spec in args.person or ["1"]:
        parts = spec.split(":")
        person = parts[0]
        garment = parts[1] if len(parts) > 1 and parts[1] else "none"
        scene = parts[2] if len(parts) > 2 and parts[2] else "room"
        sdir = root / f"p{person}-{garment}-{scene}"
        synthesize(SynthConfig(motion=args.clip, duration=args.duration, width=args.width,
                               height=args.width * 9 // 16, seed=0, cameras=args.cameras, body="human",
                               person=int(person), garment=garment, setting=scene),
                   sdir, progress=False, overwrite=True)
        truth = load_mesh_truth(sdir)
        frames = np.arange(0, truth["mesh"].shape[0], args.step)
        row = {"person": int(person), "garment": garment, "scene": scene, "frames": int(frames.size)}
        row["all"] = _floors(truth, frames, root_rel=False, subset=None)
        row["limbs"] = _floors(truth, frames, root_rel=False, subset=LIMB_JOINTS)
        row["root_relative"] = _floors(truth, frames, root_rel=True, subset=None)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
