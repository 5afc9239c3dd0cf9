"""Evaluation of a RESULT folder against its session (``vimocap evaluate RESULT``).

- Validation sensors (role ``validation``, never used by the tracker): their measured
  orientations, moved to the reference clock by ``[sync] imu_offset`` and slerped at the tracked
  frame times, against the result's virtual sensors (same ``R_WI`` and ``R_BS`` as the tracker
  used): geodesic angle in degrees per sensor and frame (the paper's measure).
- Ground truth (synthetic sessions): the true joint positions of the reference camera's frames:
  MPJPE and PA-MPJPE (mm), and the joint-angle error (degrees) per joint. On a rendered person
  (``vimocap synth --body human``) that truth is the clip's skeleton that posed the body, whose
  joints are defined otherwise than the body's own; ``mesh`` then also scores the joints against
  the rendered body's rig (:mod:`vimocap.evaluate.mesh_eval`: MPJPE over the common joints, the
  floor the joint definitions set, the offset-free MPJPE), the figure to quote.
- The images (where every camera has a masks folder; :mod:`vimocap.evaluate.image_eval`): the
  tracked model's silhouette IoU per camera and, with keypoints, their reprojection error (px):
  the measure left on a real recording without ground truth or validation sensors.

:func:`evaluate_result` returns a JSON-ready dict; ``per_frame`` holds the series.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from pathlib import Path

import numpy as np

from vimocap.evaluate.image_eval import image_agreement
from vimocap.evaluate.metrics import joint_angle_errors_deg, mpjpe_mm, pa_mpjpe_mm, summarize
from vimocap.geometry.quaternions import quat_to_matrix, resample_quaternions
from vimocap.geometry.rotations import geodesic_angle
from vimocap.results.format import TrackingResult, load_result

log = logging.getLogger(__name__)

__all__ = ["evaluate_result", "measured_orientations", "EVALUATION_FILE", "evaluation_source", "write_evaluation",
           "load_evaluation"]

#: The evaluation a RESULT folder keeps (``vimocap evaluate``, the pipeline), with its source.
EVALUATION_FILE = "evaluation.json"


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def measured_orientations(session, names, times) -> tuple[np.ndarray, np.ndarray]:
    """(T, n, 3, 3) measured ``R_IS`` of sensors ``names`` at reference-clock ``times`` (T,) and a
    (T,) mask of the times every one of them covers (NaN-free rows)."""
    from vimocap.session.inputs import read_sensor_recordings

    if session.sync is None or session.sync.imu_offset is None:
        raise ValueError(f"{session.folder}: no [sync] imu_offset: run 'vimocap sync {session.folder}' first")
    recs = {r_name: rec for r_name, rec in zip(session.imu_names, read_sensor_recordings(session)) if r_name in set(names)}
    T = len(times)
    out = np.full((T, len(names), 3, 3), np.nan)
    ok = np.ones(T, dtype=bool)
    for k, n in enumerate(names):
        t_imu = recs[n].t + session.sync.imu_offset
        inside = (times >= t_imu[0]) & (times <= t_imu[-1])
        ok &= inside
        if inside.any():
            out[inside, k] = quat_to_matrix(resample_quaternions(t_imu, recs[n].q_IS_wxyz, times[inside]))
    return out, ok


#: What the evaluation keeps of :func:`vimocap.evaluate.mesh_eval.score_tracker_joints`.
_MESH_KEYS = ("joints", "frames_scored", "mpjpe_mm", "pa_mpjpe_mm", "offset_free_mpjpe_mm", "mpjpe_mm_max",
              "frames_over_150mm", "flexion_rmse_deg_mean", "scaled_floor_mpjpe_mm", "scaled_floor_offset_free_mpjpe_mm",
              "floor_mpjpe_mm")


def _mesh_scores(result: TrackingResult, session) -> dict | None:
    """The joints scored against a rendered person's rig, or None (no mesh-rig truth)."""
    from vimocap.evaluate.mesh_eval import load_mesh_truth, score_tracker_joints

    with np.load(session.path(session.ground_truth.arrays), allow_pickle=False) as z:
        if "mesh_joints_ref" not in z:
            return None
    a = result.arrays
    sc = score_tracker_joints(a["joints"], [str(n) for n in a["joint_names"]], load_mesh_truth(session.folder),
                              a["frame_index"])
    return {k: sc[k] for k in _MESH_KEYS if k in sc}


def _stats(e) -> dict:
    s = summarize(e)
    return {"mean": _num(s.mean), "median": _num(s.median), "rms": _num(s.rms), "max": _num(s.max), "count": s.count}


def evaluate_result(result, *, images: bool = True, images_session=None) -> dict:
    """The evaluation of ``result`` (a :class:`TrackingResult` or a RESULT folder); see the module
    docstring. images: also measure the agreement with the session's masks and keypoints;
    images_session: measure it in this session's cameras instead (a folder: the same recording
    with a camera the tracking left out, on the same timeline)."""
    from vimocap.session.io import load_session

    if not isinstance(result, TrackingResult):
        result = load_result(result)
    session = load_session(result.session_path())
    a = result.arrays
    names = [str(n) for n in a["sensor_names"]]
    roles = [str(r) for r in a["sensor_roles"]]
    val = [i for i, r in enumerate(roles) if r == "validation"]
    times = a["times"]
    out: dict = {"session": str(result.session_path()), "mode": result.mode, "frames": result.frames,
                 "fps": _num(result.fps), "seconds": _num(result.seconds),
                 "init_seconds": _num(result.details.get("init_seconds", float("nan"))), "complete": result.complete,
                 "particles_x_layers": result.details.get("particles_x_layers"),
                 "timings": {k: _num(v) for k, v in result.timings.items()},
                 "validation_sensors": [names[i] for i in val]}
    per_frame: dict = {"times": times.tolist()}
    if val and result.frames:
        meas, ok = measured_orientations(session, [names[i] for i in val], times)
        virt = quat_to_matrix(a["q_IS_virtual_wxyz"][:, val])
        err = np.full((result.frames, len(val)), np.nan)
        err[ok] = np.rad2deg(geodesic_angle(virt[ok], meas[ok]))
        s = _stats(err)
        out.update(validation_deg_mean=s["mean"], validation_deg_median=s["median"], validation_deg_rms=s["rms"],
                   validation_deg_max=s["max"])
        out["validation_per_sensor"] = {names[i]: _stats(err[:, k]) for k, i in enumerate(val)}
        frame_mean = np.full(result.frames, np.nan)
        frame_mean[ok] = err[ok].mean(axis=1)
        per_frame["validation_deg"] = [_num(v) for v in frame_mean]
        per_frame["validation_deg_per_sensor"] = {names[i]: [_num(v) for v in err[:, k]] for k, i in enumerate(val)}
    else:
        out.update(validation_deg_mean=None, validation_deg_median=None, validation_deg_rms=None,
                   validation_deg_max=None)
    out.update(mpjpe_mm=None, pa_mpjpe_mm=None, mpjpe_mm_max=None, joint_angle_deg_mean=None, mesh=None)
    if session.ground_truth is not None and result.frames:
        with np.load(session.path(session.ground_truth.arrays), allow_pickle=False) as z:
            truth_j = z["joints_ref"]
            truth_p = z["poses_ref"]
            gt_joint_names = [str(n) for n in z["joint_names"]]
        idx = a["frame_index"]
        if idx.max() >= truth_j.shape[0] or gt_joint_names != [str(n) for n in a["joint_names"]]:
            raise ValueError(f"{result.folder}: frames or joints do not match the session's ground truth")
        m = mpjpe_mm(a["joints"], truth_j[idx])
        pa = pa_mpjpe_mm(a["joints"], truth_j[idx])
        ja = joint_angle_errors_deg(result.model, result.poses, truth_p[idx])
        jerr = 1000.0 * np.linalg.norm(a["joints"] - truth_j[idx], axis=-1)
        out.update(mpjpe_mm=_num(m.mean()), pa_mpjpe_mm=_num(pa.mean()), mpjpe_mm_max=_num(m.max()),
                   joint_angle_deg_mean=_num(ja.mean()), frames_over_100mm=int(np.sum(m > 100.0)))
        out["joint_error_mm"] = {str(n): _num(jerr[:, j].mean()) for j, n in enumerate(a["joint_names"])}
        out["joint_angle_deg"] = {s.name: _num(ja[:, k].mean()) for k, s in enumerate(result.model.segments)}
        per_frame["mpjpe_mm"] = [_num(v) for v in m]
        per_frame["pa_mpjpe_mm"] = [_num(v) for v in pa]
        out["mesh"] = _mesh_scores(result, session)
    out.update(silhouette_iou_mean=None, keypoint_error_px_median=None)
    agree = None
    if images and result.frames:
        agree = image_agreement(result, session if images_session is None else load_session(images_session))
        if images_session is not None:
            out["images_session"] = str(images_session)
    if agree is not None:
        out.update(silhouette_iou_mean=agree["silhouette_iou"]["mean"],
                   silhouette_iou_min=agree["silhouette_iou"]["min"],
                   silhouette_iou_per_camera={k: v["mean"] for k, v in agree["silhouette_iou_per_camera"].items()})
        per_frame["silhouette_iou"] = agree["per_frame"]["silhouette_iou"]
        if "keypoint_error_px" in agree:
            out.update(keypoint_error_px_median=agree["keypoint_error_px"]["median"],
                       keypoint_error_px_per_camera={k: v["median"]
                                                     for k, v in agree["keypoint_error_px_per_camera"].items()})
            per_frame["keypoint_error_px"] = agree["per_frame"]["keypoint_error_px"]
    out["per_frame"] = per_frame
    return out


def _sha256(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode("utf-8") + b"\0")
        if p.is_file():
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
        else:
            h.update(b"(absent)")
    return h.hexdigest()


def evaluation_source(result_folder, *, images: bool = True, images_session=None) -> dict:
    """What an evaluation of the RESULT folder was made from: SHA-256 digests of the result's own
    files (``result.toml``, ``result.npz``, ``model.toml``) and of its session's ``session.toml``
    and ground-truth arrays, with the ``images`` options. An evaluation whose source equals the
    current one is the evaluation :func:`evaluate_result` would give now. Not covered: mask or
    keypoint files replaced in place while ``session.toml`` stays the same (``vimocap detect``
    rewrites ``session.toml`` with each detection's provenance)."""
    from vimocap.session.io import load_session

    folder = Path(result_folder)
    result = load_result(folder)
    session = load_session(result.session_path())
    files = [result.session_path() / "session.toml"]
    if session.ground_truth is not None:
        files.append(session.path(session.ground_truth.arrays))
    return {"result_sha256": _sha256([folder / n for n in ("result.toml", "result.npz", "model.toml")]),
            "session_sha256": _sha256(files), "images": bool(images),
            "images_session": None if images_session is None else str(Path(images_session).resolve())}


def write_evaluation(result_folder, evaluation: dict, *, images: bool = True, images_session=None) -> Path:
    """Write ``evaluation`` (:func:`evaluate_result`'s dict, made with these ``images`` options) to
    ``RESULT/evaluation.json`` atomically, with its :func:`evaluation_source`; returns the path."""
    from vimocap.results.format import write_atomic_bytes

    path = Path(result_folder) / EVALUATION_FILE
    doc = {**evaluation, "source": evaluation_source(result_folder, images=images, images_session=images_session)}
    write_atomic_bytes(path, json.dumps(doc, indent=1).encode("utf-8"))
    return path


def load_evaluation(result_folder, *, images: bool = True, images_session=None) -> dict | None:
    """The evaluation kept in ``RESULT/evaluation.json`` if it was made from the result and the
    session as they are now, with the same ``images`` options (:func:`evaluation_source`), else
    None (absent, unreadable, older than the ``source`` record, or stale)."""
    path = Path(result_folder) / EVALUATION_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or "source" not in doc:
        return None
    try:
        now = evaluation_source(result_folder, images=images, images_session=images_session)
    except (OSError, ValueError) as exc:
        log.debug("%s: not reused (%s)", path, exc)
        return None
    if doc.pop("source") != now:
        log.info("%s: made from another result or session; evaluating again", path)
        return None
    return doc
