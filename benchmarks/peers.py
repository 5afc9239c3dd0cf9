"""Benchmark: peers on the same sessions as ``benchmarks/tracking.py --body human`` (issue #20 item 5).

``python benchmarks/peers.py --from DIR [--clips humanoid3d_walk] [--no-opensense]``

DIR is a ``tracking.py --body human --modes hybrid video imu --out DIR`` folder: per clip the
session (already detected, synchronised and calibrated) and vimocap's RESULTs. The peers read
the same session files (never the ground truth) and every row is scored against the mesh rig's
joints (:mod:`vimocap.evaluate.mesh_eval`, the same function as the vimocap rows; the rows that
score a skeleton give the clip skeleton's floor and its scaled floor, ``floor_*`` and
``scaled_floor_*``, the scale ``floor_scale`` one per session):

- ``opensense_tracking`` / ``opensense_all``: OpenSim's IMU inverse kinematics
  (``opensim.InverseKinematicsSolver`` with an ``OrientationsReference``, what
  ``IMUInverseKinematicsTool`` runs) fed the tracking sensors, resp. all ten sensors (so its
  validation error is not independent). No OpenSim model ships in the ``opensim`` wheel, so a
  minimal model is built in code from the subject model vimocap fitted (the hybrid RESULT's model,
  from the detected keypoints): the same segments, joint centres and sites, ball joints where
  vimocap has 3 rotations, pin joints for the knees and elbows, a free root. It is built in
  vimocap's world ``W`` (Z up, gravity -Z), so the orientations go in as ``R_WS = R_WI R_IS`` with
  no Y-up rotation. The IMU frames on the model are the session's nominal mountings (the R_BS
  the tracker is given), not OpenSense's IMU Placer: the placer assumes the subject stands in the
  model's default pose at the first sample, which the clip (mid-walk) does not. Orientations only:
  no global position, so these rows are compared root-relative (hip midpoint).
- ``triangulation``: the session's detected 2D keypoints (MediaPipe, as vimocap's keypoint term
  sees them) triangulated per frame (robust DLT, ``vimocap.tracking.init.triangulate_keypoints``)
  -- Pose2Sim's triangulation step; scored on the landmarks that have a mesh joint.
- ``triangulation_fit``: then a per-frame least-squares skeleton fit of the same fitted subject
  model to those points (``fit_pose_to_points``, warm-started from the previous frame): Pose2Sim's
  inverse-kinematics step done as a least-squares skeleton fit, not OpenSim marker IK.

Prints one JSON object (one line per clip first).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from vimocap.body.fk import joint_positions
from vimocap.evaluate.mesh_eval import (
    LIMB_JOINTS,
    load_mesh_truth,
    score_against_mesh,
    score_tracker_joints,
)
from vimocap.geometry.quaternions import matrix_to_quat
from vimocap.geometry.rotations import geodesic_angle
from vimocap.results.format import load_result
from vimocap.session.inputs import InputConfig, load_inputs

log = logging.getLogger("peers")

#: Landmark (COCO-17 / MediaPipe-33 names) -> mesh joint.
LANDMARK_TO_MESH = {
    "left_shoulder": "l_shoulder", "right_shoulder": "r_shoulder", "left_elbow": "l_elbow",
    "right_elbow": "r_elbow", "left_wrist": "l_wrist", "right_wrist": "r_wrist", "left_hip": "l_hip",
    "right_hip": "r_hip", "left_knee": "l_knee", "right_knee": "r_knee", "left_ankle": "l_ankle",
    "right_ankle": "r_ankle", "left_heel": "l_heel", "right_heel": "r_heel", "left_foot_index": "l_toe",
    "right_foot_index": "r_toe", "nose": "nose", "left_eye": "l_eye", "right_eye": "r_eye",
    "left_ear": "l_ear", "right_ear": "r_ear",
}


# ------------------------------------------------------------------------------------------ OpenSense
def build_opensim_model(model, imus):
    """A minimal OpenSim model of the vimocap body model ``model`` in ``W`` (Z up): one body per
    segment at its rest frame (vimocap's rest frames are ``W``-aligned), a FreeJoint root, PinJoint
    for 1-DoF joints (its axis turned onto OpenSim's pin axis z), BallJoint otherwise; ``imus``:
    (name, segment, R_BS) -> a PhysicalOffsetFrame ``<name>_imu`` on that body."""
    import opensim as osim

    R0, p0 = forward_kinematics_rest(model)
    om = osim.Model()
    om.setName("vimocap_minimal")
    om.setGravity(osim.Vec3(0.0, 0.0, -9.81))
    bodies = []
    for seg in model.segments:
        b = osim.Body(seg.name, 1.0, osim.Vec3(0.0), osim.Inertia(0.01, 0.01, 0.01))
        om.addBody(b)
        bodies.append(b)
    for j in model.joints:
        k, par = j.segment, j.parent_segment
        child = bodies[k]
        if j.type == "root":
            jt = osim.FreeJoint(j.name, om.getGround(), osim.Vec3(*p0[k]), osim.Vec3(0.0), child, osim.Vec3(0.0),
                                osim.Vec3(0.0))
        else:
            loc = osim.Vec3(*(R0[par].T @ (p0[k] - p0[par])))
            if len(j.rotation_dofs) == 1:
                axis = np.asarray(j.axes[0], dtype=np.float64)
                Rz = _rotation_z_onto(axis)  # frame whose z is the hinge axis (in the rest frames, = W)
                jt = osim.PinJoint(j.name, bodies[par], loc, osim.Vec3(*_xyz_body_fixed(R0[par].T @ Rz)), child,
                                   osim.Vec3(0.0), osim.Vec3(*_xyz_body_fixed(R0[k].T @ Rz)))
            else:
                jt = osim.BallJoint(j.name, bodies[par], loc, osim.Vec3(0.0), child, osim.Vec3(0.0), osim.Vec3(0.0))
        om.addJoint(jt)
    for name, seg, R_BS in imus:
        k = model.segment_index(seg)
        rot = osim.Rotation(osim.Mat33(*np.asarray(R0[k].T @ R_BS, dtype=np.float64).ravel()))
        f = osim.PhysicalOffsetFrame(f"{name}_imu", bodies[k], osim.Transform(rot, osim.Vec3(0.0)))
        bodies[k].addComponent(f)
    om.finalizeConnections()
    return om, bodies


def forward_kinematics_rest(model):
    from vimocap.body.fk import forward_kinematics

    R, p = forward_kinematics(model, np.zeros((1, model.n_dofs)))
    return R[0], p[0]


def _rotation_z_onto(a):
    """A rotation matrix whose third column is the unit vector ``a``."""
    a = a / np.linalg.norm(a)
    t = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(t, a)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(a, x), a], axis=1)


def _xyz_body_fixed(R):
    """OpenSim's offset-frame orientation Vec3: body-fixed X-Y-Z angles of R."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_euler("XYZ")


def opensense_ik(model, inputs, use, tmp: Path, accuracy: float = 1e-5):
    """IMU IK over the tracked frames: (T, S, 3, 3) ``R_WB`` of every segment and (T, S, 3) their
    origins, from the sensors ``use`` (indices into ``inputs.sensor_names``)."""
    import opensim as osim

    from vimocap.io.opensense_sto import write_opensense_sto

    osim.Logger.removeFileSink()  # no opensim.log in the working folder
    osim.Logger.setLevelString("warn")

    imus = [(inputs.sensor_names[i], inputs.sensor_segments[i], inputs.R_BS[i]) for i in range(len(inputs.sensor_names))]
    om, bodies = build_opensim_model(model, imus)
    R_WS = np.einsum("ab,tsbc->tsac", inputs.R_WI, inputs.R_IS)
    sto = tmp / "orientations_W.sto"
    t = inputs.frame_times
    write_opensense_sto(sto, t, {f"{inputs.sensor_names[i]}_imu": matrix_to_quat(R_WS[:, i]) for i in use})
    qt = osim.TimeSeriesTableQuaternion(str(sto))
    rot = osim.OpenSenseUtilities.convertQuaternionsToRotations(qt)
    oref = osim.OrientationsReference(rot)
    state = om.initSystem()
    solver = osim.InverseKinematicsSolver(om, osim.MarkersReference(), oref, osim.SimTKArrayCoordinateReference(),
                                          float("inf"))
    solver.setAccuracy(accuracy)
    S = len(bodies)
    R = np.empty((len(t), S, 3, 3))
    P = np.empty((len(t), S, 3))
    state.setTime(float(t[0]))
    solver.assemble(state)
    for n, tn in enumerate(t):
        state.setTime(float(tn))
        solver.track(state)
        om.realizePosition(state)
        for k, b in enumerate(bodies):
            X = b.getTransformInGround(state)
            Rm = X.R().asMat33()
            R[n, k] = [[Rm.get(r, c) for c in range(3)] for r in range(3)]
            p = X.p()
            P[n, k] = [p.get(0), p.get(1), p.get(2)]
    return R, P


def positions_from_segments(model, R, P):
    """(T, J, 3) ``model.joint_position_names`` from segment rotations (T, S, 3, 3) and origins
    (T, S, 3) (rest frames W-aligned: a site at rest offset d from its segment is at P + R d)."""
    R0, p0 = forward_kinematics_rest(model)
    rest = joint_positions(model, np.zeros((1, model.n_dofs)))[0]
    seg_of = {j.name: j.segment for j in model.joints}
    seg_of.update({s.name: model.segment_index(s.segment) for s in model.sites})
    out = []
    for n, name in enumerate(model.joint_position_names):
        k = seg_of[name]
        d = R0[k].T @ (rest[n] - p0[k])
        out.append(P[:, k] + np.einsum("tab,b->ta", R[:, k], d))
    return np.stack(out, axis=1)


def validation_deg(inputs, model, R):
    """(T, V) degrees: measured validation orientations vs the segments' virtual sensors."""
    val = [i for i, r in enumerate(inputs.sensor_roles) if r == "validation"]
    virt = np.stack([inputs.R_WI.T @ R[:, model.segment_index(inputs.sensor_segments[i])] @ inputs.R_BS[i] for i in val],
                    axis=1)
    return {inputs.sensor_names[i]: float(np.nanmean(np.rad2deg(geodesic_angle(virt[:, k], inputs.R_IS[:, i]))))
            for k, i in enumerate(val)}


# ------------------------------------------------------------------------------------ triangulation
def triangulate_session(inputs):
    """(T, L, 3) triangulated landmarks (NaN where < 2 views) and their names, from the session's
    detected keypoints at the tracked frames (full-resolution cameras)."""
    from vimocap.session.io import load_cameras
    from vimocap.tracking.init import triangulate_keypoints

    cams = load_cameras(inputs.session)
    tracks = inputs.keypoint_tracks
    if tracks is None:
        raise ValueError(f"{inputs.session.folder}: no keypoints in every camera (run vimocap detect)")
    names = list(tracks[0].names)
    out = np.full((inputs.frames, len(names), 3), np.nan)
    for n in range(inputs.frames):
        kp = np.stack([tr.at(int(inputs.camera_frames[n, c])) for c, tr in enumerate(tracks)])
        out[n] = triangulate_keypoints(cams, kp)[0]
    return out, names, tracks[0].format


#: The fewest matched points a frame's skeleton fit takes (``fit_pose_to_points`` refuses fewer).
MIN_FIT_POINTS = 6


def fit_skeleton(model, points, fmt, rng):
    """(T, J, 3) joints of ``model`` (``model.joint_position_names``) fitted per frame to the
    triangulated landmarks ``points`` (T, L, 3) of format ``fmt`` (NaN: not triangulated).

    A matched point of ``keypoint_mapping(fmt, model)`` counts where all its landmarks are
    triangulated. A frame with fewer than :data:`MIN_FIT_POINTS` of them gives NaN joints (left out
    of the scores, as a triangulated landmark that is missing); the next frame is warm-started
    from the last fitted one (a full search where none was fitted yet)."""
    from vimocap.tracking.init import fit_pose_to_points
    from vimocap.vision.keypoints import keypoint_mapping

    mapping = keypoint_mapping(fmt, model)
    A = mapping.landmark_weights  # (J, L): matched points as weighted means of landmarks
    out = np.full((points.shape[0], len(model.joint_position_names), 3), np.nan)
    prev = None
    for n in range(points.shape[0]):
        ok = np.isfinite(points[n]).all(axis=1)
        Pt = A @ np.where(ok[:, None], points[n], 0.0)
        w = np.where(((A > 0) & ~ok[None, :]).any(axis=1), 0.0, 1.0)
        if np.count_nonzero(w) < MIN_FIT_POINTS:
            log.info("frame %d: %d matched points triangulated (< %d): no skeleton fit", n, np.count_nonzero(w),
                     MIN_FIT_POINTS)
            continue
        if prev is None:
            fit = fit_pose_to_points(model, mapping, Pt, w, fit_scale=False, rng=rng)
        else:
            fit = fit_pose_to_points(model, mapping, Pt, w, fit_scale=False, headings=0, restarts=0, x0=prev,
                                     reference=prev, rng=rng)
        prev = fit.pose
        out[n] = joint_positions(model, fit.pose[None])[0]
    return out


# ----------------------------------------------------------------------------------------------- main
def _keep(d):
    """The reported figures of a :func:`score_against_mesh` dict (None where it has none: the
    triangulation rows have no floor; the scaled floor's PA-MPJPE and flexion are the floor's)."""
    keys = ("mpjpe_mm", "floor_mpjpe_mm", "scaled_floor_mpjpe_mm", "offset_free_mpjpe_mm",
            "floor_offset_free_mpjpe_mm", "scaled_floor_offset_free_mpjpe_mm", "pa_mpjpe_mm", "floor_pa_mpjpe_mm",
            "mpjpe_mm_max", "frames_over_150mm", "flexion_rmse_deg_mean", "floor_flexion_rmse_deg_mean",
            "flexion_rmse_deg", "floor_scale", "joints", "root_relative")
    return {k: d.get(k) for k in keys}


def run_clip(folder: Path, opensense: bool, rng) -> dict:
    sdir = folder / "session"
    hyb = load_result(folder / "result-hybrid")
    model = hyb.model  # the subject vimocap fitted from the detected keypoints
    truth = load_mesh_truth(sdir)
    inputs = load_inputs(sdir, InputConfig(step=int(hyb.details.get("step", 2)) if "step" in hyb.details else 2))
    if not np.array_equal(inputs.frame_index, hyb.arrays["frame_index"]):
        raise ValueError(f"{folder}: the peers' frames differ from the hybrid RESULT's")
    idx = inputs.frame_index
    rows: dict = {}
    for mode in ("hybrid", "video", "imu"):
        r = folder / f"result-{mode}"
        if not r.is_dir():
            continue
        res = load_result(r)
        names = [str(n) for n in res.arrays["joint_names"]]
        rows[f"vimocap_{mode}"] = {"fps": res.fps, **_keep(score_tracker_joints(res.arrays["joints"], names, truth,
                                                                               res.arrays["frame_index"])),
                                   "root_relative_scores": _keep(score_tracker_joints(
                                       res.arrays["joints"], names, truth, res.arrays["frame_index"], root_rel=True)),
                                   "limbs": _keep(score_tracker_joints(res.arrays["joints"], names, truth,
                                                                       res.arrays["frame_index"], subset=LIMB_JOINTS)),
                                   "limbs_root_relative": _keep(score_tracker_joints(
                                       res.arrays["joints"], names, truth, res.arrays["frame_index"], root_rel=True,
                                       subset=LIMB_JOINTS))}
    jn = list(model.joint_position_names)
    if opensense:
        track = [i for i, r in enumerate(inputs.sensor_roles) if r == "tracking"]
        with tempfile.TemporaryDirectory() as tmp:
            for label, use in (("opensense_tracking", track), ("opensense_all", list(range(len(inputs.sensor_names))))):
                t0 = time.perf_counter()
                R, P = opensense_ik(model, inputs, use, Path(tmp))
                sec = time.perf_counter() - t0
                J = positions_from_segments(model, R, P)
                rows[label] = {"sensors": [inputs.sensor_names[i] for i in use], "fps": len(idx) / sec,
                               **_keep(score_tracker_joints(J, jn, truth, idx, root_rel=True)),
                               "limbs_root_relative": _keep(score_tracker_joints(J, jn, truth, idx, root_rel=True,
                                                                                 subset=LIMB_JOINTS)),
                               "validation_deg_per_sensor": validation_deg(inputs, model, R),
                               "validation_independent": label == "opensense_tracking"}
    t0 = time.perf_counter()
    pts, lnames, fmt = triangulate_session(inputs)
    sec_tri = time.perf_counter() - t0
    keep = [i for i, n in enumerate(lnames) if n in LANDMARK_TO_MESH]
    rows["triangulation"] = {"format": fmt, "fps": len(idx) / sec_tri, "missing_fraction":
                             float(np.mean(~np.isfinite(pts[:, keep]).all(axis=-1))),
                             **_keep(score_against_mesh(pts[:, keep],
                                                        [LANDMARK_TO_MESH[lnames[i]] for i in keep],
                                                        truth["mesh"][idx], truth["mesh_names"])),
                             "limbs": _keep(score_against_mesh(pts[:, keep], [LANDMARK_TO_MESH[lnames[i]] for i in keep],
                                                               truth["mesh"][idx], truth["mesh_names"],
                                                               joints=LIMB_JOINTS)),
                             "limbs_root_relative": _keep(score_against_mesh(
                                 pts[:, keep], [LANDMARK_TO_MESH[lnames[i]] for i in keep], truth["mesh"][idx],
                                 truth["mesh_names"], joints=LIMB_JOINTS, root_rel=True))}
    t0 = time.perf_counter()
    J = fit_skeleton(model, pts, fmt, rng)
    rows["triangulation_fit"] = {"fps": len(idx) / (sec_tri + time.perf_counter() - t0),
                                 **_keep(score_tracker_joints(J, jn, truth, idx)),
                                 "root_relative_scores": _keep(score_tracker_joints(J, jn, truth, idx, root_rel=True)),
                                 "limbs": _keep(score_tracker_joints(J, jn, truth, idx, subset=LIMB_JOINTS)),
                                 "limbs_root_relative": _keep(score_tracker_joints(J, jn, truth, idx, root_rel=True,
                                                                                   subset=LIMB_JOINTS))}
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="src", required=True, help="a tracking.py --body human --out folder")
    ap.add_argument("--clips", nargs="*", help="clip folders under --from (default: all with a session)")
    ap.add_argument("--no-opensense", action="store_true", help="skip the OpenSense rows (no opensim installed)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    src = Path(args.src)
    clips = args.clips or sorted(p.name for p in src.iterdir() if (p / "session").is_dir())
    report = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_avg_start": os.getloadavg()},
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "clips": {}}
    if not args.no_opensense:
        import opensim

        report["opensim"] = opensim.__version__
    rng = np.random.default_rng(args.seed)
    for c in clips:
        rows = run_clip(src / c, not args.no_opensense, rng)
        report["clips"][c] = rows
        brief = ("mpjpe_mm", "floor_mpjpe_mm", "scaled_floor_mpjpe_mm", "root_relative")
        print(json.dumps({c: {k: {kk: v.get(kk) for kk in brief} for k, v in rows.items()}}), flush=True)
    report["machine"]["load_avg_end"] = os.getloadavg()
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
