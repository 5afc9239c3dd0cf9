"""``vimocap report RESULT``: one self-contained HTML page about a tracking result (and optionally
a second result to compare with, e.g. video-only against hybrid).

Sections: summary, timings, synchronisation (``[sync]``: camera offsets with their confidences,
the IMU offset, the audio cross-correlation when the videos are short), calibration (``R_WI``
heading and tilt, ``[calibration]`` residuals), validation-sensor orientation error over time,
joint position and joint-angle errors, joint angles over time (with the ground truth, dashed, on
synthetic sessions) and the tracked model drawn onto a few camera frames.

Plots are inline base64 PNG images (matplotlib, Agg), camera overlays inline JPEG, the CSS is
inline: the file opens anywhere, offline. The numbers shown are also embedded as JSON
(``<script type="application/json" id="report-data">``). Optional parts (audio correlation,
overlays) that fail are left out with a warning in the log and a note in the page.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap._files import to_plain
from vimocap._validate import check_int

from vimocap.report import html as H
from vimocap.results.format import TrackingResult, load_result, write_atomic_bytes

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_NAME", "ReportConfig", "write_report", "build_report"]

#: Default output, inside the RESULT folder.
DEFAULT_NAME = "report.html"

#: Joint-angle panels: rows of (right, left) DoF names.
ANGLE_LAYOUT = (("r_hip_y", "l_hip_y"), ("r_hip_x", "l_hip_x"), ("r_hip_z", "l_hip_z"),
                ("r_knee_y", "l_knee_y"), ("r_elbow_y", "l_elbow_y"))


@dataclass(frozen=True)
class ReportConfig:
    """Options of :func:`write_report`.

    overlay_frames: tracked frames shown per camera with the model drawn on (0: no overlays).
    overlay_width: width of each overlay frame, pixels (never enlarged).
    audio: draw the audio cross-correlation of each camera against the reference camera when
    every video is at most ``audio_max_s`` seconds long (reading long audio is slow).
    """

    overlay_frames: int = 3
    overlay_width: int = 320
    audio: bool = True
    audio_max_s: float = 120.0

    def __post_init__(self) -> None:
        check_int(self.overlay_frames, "overlay_frames", 0, 20)
        check_int(self.overlay_width, "overlay_width (pixels)", 32, 1920)
        if not (isinstance(self.audio_max_s, (int, float)) and math.isfinite(self.audio_max_s)
                and self.audio_max_s > 0):
            raise ValueError(f"audio_max_s: expected a positive number of seconds, got {self.audio_max_s!r}")


# ============================================================================ helpers
def _load(result, what: str) -> TrackingResult:
    if isinstance(result, TrackingResult):
        return result
    if not isinstance(result, (str, Path)):
        raise ValueError(f"{what}: expected a RESULT folder or a TrackingResult, got {type(result).__name__}")
    return load_result(result)


def _series(values, n: int) -> np.ndarray:
    if values is None:
        return np.full(n, np.nan)
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def _clean(value):
    """JSON-ready: NaN / inf -> None, numpy -> Python."""
    return to_plain(value)


def _flat(table: Mapping, prefix: str = "") -> list[tuple[str, object]]:
    """Scalar entries of a nested table as ``(dotted.key, value)``."""
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out += _flat(v, key + ".")
        elif isinstance(v, (list, tuple)):
            out.append((key, ", ".join(H.fmt(x, 4) for x in v) if len(v) <= 6 else f"[{len(v)} values]"))
        else:
            out.append((key, v))
    return out


def heading_tilt_deg(R_WI) -> tuple[float, float]:
    """Heading (rotation about world Z of the IMU frame's x axis) and tilt (angle between the two
    frames' Z axes) of ``R_WI``, degrees."""
    R = np.asarray(R_WI, dtype=np.float64)
    return math.degrees(math.atan2(R[1, 0], R[0, 0])), math.degrees(math.acos(float(np.clip(R[2, 2], -1.0, 1.0))))


def _angle_deg(R1, R2) -> float:
    from vimocap.geometry.rotations import geodesic_angle

    return float(np.rad2deg(geodesic_angle(np.asarray(R1, dtype=np.float64), np.asarray(R2, dtype=np.float64))))


@dataclass
class _Entry:
    """One result in the report with its evaluation."""

    result: TrackingResult
    label: str
    evaluation: dict
    error: str | None = None


def _labels(results: Sequence[TrackingResult]) -> list[str]:
    modes = [r.mode for r in results]
    if len(set(modes)) == len(modes):
        return modes
    return [f"{Path(r.folder).name if r.folder else 'result'} ({r.mode})" for r in results]


def _evaluate(result: TrackingResult, label: str) -> _Entry:
    from vimocap.evaluate.result_eval import evaluate_result, load_evaluation

    # the pipeline and `vimocap evaluate` keep the evaluation in the RESULT: reused where it was
    # made from this result and session (the image agreement reads every mask of the session)
    kept = None if result.folder is None else load_evaluation(result.folder)
    if kept is not None:
        log.info("%s: the evaluation in %s/evaluation.json", label, result.folder)
        return _Entry(result, label, kept)
    try:
        with warnings.catch_warnings():  # frames no validation sensor covers: NaN there, as intended
            warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)
            ev = evaluate_result(result)
    except ValueError as exc:
        log.warning("%s: no evaluation (%s)", label, exc)
        return _Entry(result, label, {"per_frame": {}}, str(exc))
    return _Entry(result, label, ev)


def _truth(session):
    """(truth.npz arrays as a dict) of a synthetic session, or None."""
    if session.ground_truth is None:
        return None
    try:
        with np.load(session.path(session.ground_truth.arrays), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        log.warning("%s: ground truth unreadable (%s)", session.folder, exc)
        return None


# ============================================================================ sections
def _summary(entries: Sequence[_Entry]) -> str:
    labels = [e.label for e in entries]
    rows = []

    def row(name, key, digits=2, fn=None):
        vals = [fn(e) if fn else e.evaluation.get(key) for e in entries]
        rows.append([name] + [v if isinstance(v, str) else H.fmt(v, digits) for v in vals])

    row("mode", None, fn=lambda e: e.result.mode)
    row("frames", None, fn=lambda e: e.result.frames)
    row("time span, s", None, fn=lambda e: float(e.result.times[-1] - e.result.times[0]) if e.result.frames else None)
    row("complete", None, fn=lambda e: "yes" if e.result.complete else "no (checkpoint)")
    row("tracking speed, frames/s", None, 2, fn=lambda e: e.result.fps if math.isfinite(e.result.fps) else None)
    row("particles x layers", None, fn=lambda e: e.result.details.get("particles_x_layers"))
    row("validation error mean, deg", "validation_deg_mean")
    row("validation error median, deg", "validation_deg_median")
    row("validation error RMS, deg", "validation_deg_rms")
    row("validation error max, deg", "validation_deg_max")
    row("MPJPE, mm", "mpjpe_mm", 1)
    row("PA-MPJPE, mm", "pa_mpjpe_mm", 1)
    row("MPJPE max, mm", "mpjpe_mm_max", 1)
    if any(e.evaluation.get("mesh") for e in entries):
        def mesh(key):
            return lambda e: (e.evaluation.get("mesh") or {}).get(key)

        row("MPJPE, rendered body's joints, mm", None, 1, fn=mesh("mpjpe_mm"))
        row("PA-MPJPE, rendered body's joints, mm", None, 1, fn=mesh("pa_mpjpe_mm"))
        row("offset-free MPJPE, rendered body's joints, mm", None, 1, fn=mesh("offset_free_mpjpe_mm"))
        row("joint-definition floor, mm", None, 1, fn=mesh("scaled_floor_mpjpe_mm"))
    row("joint-angle error mean, deg", "joint_angle_deg_mean")
    row("frames over 100 mm", "frames_over_100mm")
    row("silhouette IoU mean", "silhouette_iou_mean", 3)
    row("keypoint error median, px", "keypoint_error_px_median", 1)
    body = [H.table(["", *labels], rows)]
    for e in entries:
        body.append(H.note(f"{e.label}: {e.result.folder or '(in memory)'}; session {e.result.session_path()}"))
        if e.error:
            body.append(H.note(f"{e.label}: not evaluated: {e.error}"))
    if all(e.evaluation.get("mpjpe_mm") is None for e in entries):
        body.append(H.note("MPJPE and joint-angle errors need a session with ground truth (synthetic sessions)."))
    elif any(e.evaluation.get("mesh") for e in entries):
        body.append(H.note("A rendered person: MPJPE and PA-MPJPE are against the clip's skeleton that posed the body, "
                           "whose joints are defined otherwise than the body's own; the rows on the rendered body's "
                           "joints score the common joints of its rig, beside the floor that the joint definitions "
                           "alone set there (the clip's skeleton scaled to the person, scored the same way)."))
    timings = sorted({k for e in entries for k in e.result.timings})
    if timings:
        trows = []
        for k in timings:
            r = [k]
            for e in entries:
                v = e.result.timings.get(k)
                n = max(e.result.frames, 1)
                r.append("-" if v is None else f"{float(v):.2f} s ({1000.0 * float(v) / n:.1f} ms/frame)")
            trows.append(r)
        body += ["<h3>Timings</h3>", H.table(["stage", *[e.label for e in entries]], trows)]
    return H.section("summary", "Summary", body)


def _audio_curves(session, max_s: float) -> tuple[list, str | None]:
    """Cross-correlation of each camera's audio against the reference camera's, as offsets
    (``t_ref = t_k + offset``) and a normalised curve, within 2 s of the stored offset."""
    import cv2
    from scipy.fft import irfft, next_fast_len

    from vimocap.sync.audio_io import read_audio, resample
    from vimocap.sync.gcc import fade, weighted_cross_spectrum

    sync = session.sync
    for c in session.cameras:
        cap = cv2.VideoCapture(str(session.path(c.video)))
        n = cap.get(cv2.CAP_PROP_FRAME_COUNT) if cap.isOpened() else 0.0
        cap.release()
        if not n or n / c.fps > max_s:
            return [], (f"audio correlation not drawn: {c.name}'s video is longer than {max_s:g} s "
                        "or its length is unknown")
    rate = 8000.0
    tracks = {c.name: resample(read_audio(session.path(c.video)), rate) for c in session.cameras}
    ref = tracks[sync.reference]
    a = fade(ref.samples, int(0.05 * rate))
    curves = []
    for name, tr in tracks.items():
        if name == sync.reference or name not in sync.camera_offsets:
            continue
        b = fade(tr.samples, int(0.05 * rate))
        nfft = next_fast_len(a.shape[0] + b.shape[0], real=True)
        r = irfft(weighted_cross_spectrum(a, b, rate, nfft, weighting="phat", band=(100.0, 3900.0)), nfft)
        off = float(sync.camera_offsets[name])
        lag0 = (off - ref.t0 + tr.t0) * rate  # lag L (samples): b[n] ~ a[n + L]
        lags = np.arange(int(np.floor(lag0 - 2 * rate)), int(np.ceil(lag0 + 2 * rate)) + 1)
        lags = lags[(lags > -b.shape[0]) & (lags < a.shape[0])]
        if lags.size < 2:
            continue
        curves.append((name, lags / rate + ref.t0 - tr.t0, r[lags % nfft], off))
    return curves, None


def _sync(session, truth, config: ReportConfig) -> str:
    from vimocap.report import figures as F

    sync = session.sync
    if sync is None:
        return H.section("sync", "Synchronisation",
                         [H.note(f"The session has no [sync] section: run 'vimocap sync {session.folder}'.")])
    details = dict(sync.details)
    conf = details.get("confidence")
    conf = conf if isinstance(conf, Mapping) else {}
    true_off = {}
    if truth is not None and "camera_names" in truth and "camera_offsets" in truth:
        true_off = {str(n): float(o) for n, o in zip(truth["camera_names"], truth["camera_offsets"])}
    header = ["camera", "offset, s", "drift, ppm", "confidence", "fps"]
    if true_off:
        header += ["true offset, s", "error, ms"]
    rows = []
    for c in session.cameras:
        off = sync.camera_offsets.get(c.name)
        r = [c.name + (" (reference)" if c.name == sync.reference else ""),
             H.fmt(off, 6), H.fmt(None if c.name not in sync.camera_drifts else 1e6 * sync.camera_drifts[c.name], 2),
             H.fmt(conf.get(c.name), 1), H.fmt(c.fps, 3)]
        if true_off:
            t = true_off.get(c.name)
            r += [H.fmt(t, 6), H.fmt(None if t is None or off is None else 1000.0 * (off - t), 2)]
        rows.append(r)
    imu = ["IMU clock", H.fmt(sync.imu_offset, 6), H.fmt(details.get("imu_drift_ppm"), 2), "-", "-"]
    if true_off:
        t = float(truth["imu_offset"]) if "imu_offset" in truth else None
        imu += [H.fmt(t, 6), H.fmt(None if t is None or sync.imu_offset is None else 1000.0 * (sync.imu_offset - t), 2)]
    rows.append(imu)
    body = [f'<p class="meta">reference camera <b>{H.esc(sync.reference)}</b>; method: {H.esc(sync.method or "-")}; '
            "convention t_ref = t_k + offset_k</p>", H.table(header, rows)]
    rest = [(k, v) for k, v in _flat({k: v for k, v in details.items() if k != "confidence"})]
    if rest:
        body += ["<h3>Details</h3>", H.table(["[sync.details]", "value"], rest, digits=4)]
    if config.audio and len(session.cameras) > 1:
        try:
            curves, why = _audio_curves(session, config.audio_max_s)
            if curves:
                body += ["<h3>Audio cross-correlation against the reference camera</h3>",
                         H.image(F.correlation_peaks(curves), "audio cross-correlation peaks"),
                         H.note("GCC-PHAT at 8 kHz within 2 s of the stored offset (dashed red line).")]
            elif why:
                body.append(H.note(why))
        except Exception as exc:  # optional: a damaged audio track must not cost the report
            log.warning("audio correlation not drawn: %s", exc)
            body.append(H.note(f"audio correlation not drawn: {exc}"))
    return H.section("sync", "Synchronisation", body)


def _calibration(session, entries: Sequence[_Entry], truth) -> str:
    cal = session.calibration
    body = []
    header = ["R_WI", "heading, deg", "tilt, deg"]
    R_true = None if truth is None or "R_WI" not in truth else truth["R_WI"]
    if R_true is not None:
        header.append("error vs truth, deg")
    rows = []
    if cal is not None and cal.R_WI is not None:
        rows.append(["session [calibration]", *heading_tilt_deg(cal.R_WI)]
                    + ([_angle_deg(cal.R_WI, R_true)] if R_true is not None else []))
    for e in entries:
        R = e.result.arrays["R_WI"]
        rows.append([f"used by {e.label}", *heading_tilt_deg(R)] + ([_angle_deg(R, R_true)] if R_true is not None
                                                                     else []))
    if R_true is not None:
        rows.append(["ground truth", *heading_tilt_deg(R_true), 0.0])
    body.append(H.table(header, rows))
    if cal is None:
        body.append(H.note(f"The session has no [calibration] section (run 'vimocap calibrate {session.folder}'); "
                           "the results' own R_WI is shown."))
        return H.section("calibration", "Calibration", body)
    body.insert(0, f'<p class="meta">method: {H.esc(cal.method or "-")}</p>')
    details = dict(cal.details)
    resid = details.pop("R_BS_residuals", None)
    flat = _flat(details)
    if flat:
        body += ["<h3>Details</h3>", H.table(["[calibration.details]", "value"], flat, digits=3)]
    if isinstance(resid, Mapping) and resid:
        keys = sorted({k for v in resid.values() if isinstance(v, Mapping) for k in v})
        body += ["<h3>R_BS residuals per sensor</h3>",
                 H.table(["sensor", *keys], [[n, *[v.get(k) for k in keys]] for n, v in resid.items()
                                             if isinstance(v, Mapping)])]
    if cal.R_BS:
        body.append(H.note(f"R_BS estimated for {len(cal.R_BS)} sensors: {', '.join(sorted(cal.R_BS))}"))
    return H.section("calibration", "Calibration", body)


def _validation(entries: Sequence[_Entry]) -> str:
    from vimocap.report import figures as F

    sensors = []
    for e in entries:
        for n in e.evaluation.get("validation_sensors", []):
            if n not in sensors:
                sensors.append(n)
    if not sensors or all("validation_deg" not in e.evaluation.get("per_frame", {}) for e in entries):
        return H.section("validation", "Validation sensors",
                         [H.note("No validation sensors (role 'validation') were evaluated.")])
    series = []
    for e in entries:
        pf = e.evaluation.get("per_frame", {})
        n = e.result.frames
        vals = {"mean of sensors": _series(pf.get("validation_deg"), n)}
        for s, v in pf.get("validation_deg_per_sensor", {}).items():
            vals[s] = _series(v, n)
        series.append(F.Series(e.label, e.result.times, vals))
    img = F.time_series_grid(series, ["mean of sensors", *sensors], ylabel="deg",
                             title="validation sensors: orientation error (measured vs virtual)")
    keys = ("mean", "median", "rms", "max")
    rows = []
    for s in sensors:
        r = [s]
        for e in entries:
            st = e.evaluation.get("validation_per_sensor", {}).get(s, {})
            r += [st.get(k) for k in keys]
        rows.append(r)
    header = ["sensor"] + [f"{e.label} {k}" for e in entries for k in keys]
    body = [H.image(img, "validation orientation error over time"),
            H.table(header, rows), H.note("Geodesic angle between each validation sensor's measured orientation "
                                          "and the virtual sensor of the estimate, degrees.")]
    return H.section("validation", "Validation orientation error", body)


def _images(entries: Sequence[_Entry]) -> str:
    """The tracked model against the images: silhouette IoU and keypoint error (real recordings)."""
    from vimocap.report import figures as F

    if all(e.evaluation.get("silhouette_iou_mean") is None for e in entries):
        return H.section("images", "Image agreement",
                         [H.note("Not measured: the session's cameras have no masks folders.")])
    series = [F.Series(e.label, e.result.times,
                       {"silhouette IoU (mean of cameras)": _series(e.evaluation.get("per_frame", {}).get(
                           "silhouette_iou"), e.result.frames)}) for e in entries]
    img = F.time_series_grid(series, ["silhouette IoU (mean of cameras)"], ylabel="IoU", cols=1,
                             title="tracked model's silhouette vs the person masks")
    cams: list[str] = []
    for e in entries:
        for c in e.evaluation.get("silhouette_iou_per_camera") or {}:
            if c not in cams:
                cams.append(c)
    rows = []
    for c in cams:
        r = [c]
        for e in entries:
            r += [(e.evaluation.get("silhouette_iou_per_camera") or {}).get(c),
                  (e.evaluation.get("keypoint_error_px_per_camera") or {}).get(c)]
        rows.append(r)
    header = ["camera"] + [f"{e.label} {k}" for e in entries for k in ("IoU", "keypoint error, px")]
    body = [H.image(img, "silhouette IoU over time"), H.table(header, rows, digits=3),
            H.note("IoU of the tracked model's silhouette and the camera's person mask at the working resolution "
                   "(1: identical); keypoint error: median distance (full-resolution pixels) of the detected 2D "
                   "keypoints to the model's matching points. A camera the tracking used agrees by construction "
                   "better than one left out (vimocap evaluate --images-session).")]
    return H.section("images", "Image agreement", body)


def _joints(entries: Sequence[_Entry]) -> str:
    from vimocap.report import figures as F

    have = [e for e in entries if e.evaluation.get("joint_error_mm")]
    if not have:
        return H.section("joints", "Joint errors",
                         [H.note("No ground truth: joint position and joint-angle errors need a synthetic session.")])
    body = []
    series = [F.Series(e.label, e.result.times,
                       {"MPJPE": _series(e.evaluation["per_frame"].get("mpjpe_mm"), e.result.frames),
                        "PA-MPJPE": _series(e.evaluation["per_frame"].get("pa_mpjpe_mm"), e.result.frames)})
              for e in have]
    body.append(H.image(F.time_series_grid(series, ["MPJPE", "PA-MPJPE"], ylabel="mm", cols=2,
                                           title="joint position error over time"), "MPJPE over time"))
    joints = list(have[0].evaluation["joint_error_mm"])
    vals = [[e.evaluation["joint_error_mm"].get(j) for j in joints] for e in have]
    body.append(H.image(F.grouped_bars(joints, vals, [e.label for e in have], ylabel="mean position error, mm",
                                       title="per-joint position error"), "per-joint position error"))
    segs = list(have[0].evaluation.get("joint_angle_deg", {}))
    if segs:
        vals = [[e.evaluation.get("joint_angle_deg", {}).get(s) for s in segs] for e in have]
        body.append(H.image(F.grouped_bars(segs, vals, [e.label for e in have], ylabel="mean orientation error, deg",
                                           title="per-segment joint-angle error (segment orientation vs truth)"),
                            "per-segment joint-angle error"))
        body.append(H.table(["segment", *[f"{e.label}, deg" for e in have]],
                            [[s, *[e.evaluation["joint_angle_deg"].get(s) for e in have]] for s in segs]))
    return H.section("joints", "Joint position and joint-angle errors", body)


def _angles(entries: Sequence[_Entry], truth) -> str:
    from vimocap.report import figures as F

    primary = entries[0].result
    names = set(primary.model.dof_names)
    layout = [[n if n in names else None for n in row] for row in ANGLE_LAYOUT]
    layout = [row for row in layout if any(row)]
    if not layout or primary.frames == 0:
        return H.section("angles", "Joint angles", [H.note("No hip, knee or elbow DoFs to plot.")])
    wanted = [n for row in layout for n in row if n]
    series = []
    for e in entries:
        r = e.result
        dofs = list(r.model.dof_names)
        series.append(F.Series(e.label, r.times,
                               {n: np.rad2deg(r.poses[:, dofs.index(n)]) for n in wanted if n in dofs}))
    truth_s = None
    err_rows = []
    if truth is not None and "poses_ref" in truth and "dof_names" in truth:
        tdofs = [str(n) for n in truth["dof_names"]]
        idx = primary.arrays["frame_index"]
        if idx.size and idx.min() >= 0 and idx.max() < truth["poses_ref"].shape[0]:
            tp = truth["poses_ref"][idx]
            truth_s = F.Series("ground truth", primary.times,
                               {n: np.rad2deg(tp[:, tdofs.index(n)]) for n in wanted if n in tdofs})
            for n in wanted:
                if n not in truth_s.values:
                    continue
                row: list = [n]
                for e, s in zip(entries, series):
                    res = e.result
                    fi = res.arrays["frame_index"]
                    if n not in s.values or res.frames == 0 or fi.min() < 0 or fi.max() >= len(truth["poses_ref"]):
                        row.append(None)
                        continue
                    t = truth["poses_ref"][fi, tdofs.index(n)]  # radians
                    d = np.angle(np.exp(1j * (np.deg2rad(s.values[n]) - t)))
                    row.append(float(np.rad2deg(np.sqrt(np.mean(d ** 2)))))
                err_rows.append(row)
        else:
            log.warning("frame_index outside the ground truth's frames: no truth in the joint-angle plots")
    body = [H.image(F.joint_angles(series, truth_s, layout, title="joint angles (right | left)"),
                    "joint angles over time")]
    if err_rows:
        body += ["<h3>Joint-angle RMS error vs ground truth</h3>",
                 H.table(["DoF", *[f"{e.label}, deg" for e in entries]], err_rows)]
    return H.section("angles", "Joint angles", body)


def _overlays(session, entries: Sequence[_Entry], config: ReportConfig) -> tuple[str, list]:
    import cv2

    from vimocap.report.overlays import OUTLINE_BGR, overlay_images, pick_frames
    from vimocap.session.io import load_cameras

    primary = entries[0].result
    if config.overlay_frames == 0:
        return H.section("overlays", "Model on the camera frames", [H.note("Overlays turned off.")]), []
    try:
        cams = load_cameras(session)
        tracked = pick_frames(primary.frames, config.overlay_frames)
        ovs = overlay_images(session, cams, [e.result for e in entries], tracked, width=config.overlay_width)
    except Exception as exc:  # optional: unreadable videos must not cost the report
        log.warning("overlays not drawn: %s", exc)
        return H.section("overlays", "Model on the camera frames", [H.note(f"Overlays not drawn: {exc}")]), []

    def css(bgr):
        return f"rgb({bgr[2]},{bgr[1]},{bgr[0]})"

    legend = " ".join(f'<span style="color:{css(OUTLINE_BGR[k])}; font-weight:600">&#9632; {H.esc(e.label)}</span>'
                      for k, e in enumerate(entries[:len(OUTLINE_BGR)]))
    body = [f'<p class="meta">outline of the tracked capsule model: {legend} (the first one filled)</p>']
    info = []
    for ov in ovs:
        ok, jpg = cv2.imencode(".jpg", ov.image, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            continue
        body += [f"<h3>{H.esc(ov.camera)}</h3>", H.image(jpg.tobytes(), f"overlay {ov.camera}", mime="image/jpeg",
                                                         cls="overlay")]
        info.append({"camera": ov.camera, "frames": list(ov.frames), "tracked": list(ov.tracked)})
    if not ovs:
        body.append(H.note("No camera frame could be decoded for the chosen frames."))
    return H.section("overlays", "Model on the camera frames", body), info


# ============================================================================ the page
def build_report(result, compare=None, config: ReportConfig = ReportConfig()) -> str:
    """The report's HTML text for ``result`` (a RESULT folder or :class:`TrackingResult`) and an
    optional second result ``compare``."""
    from vimocap import __version__
    from vimocap.session.io import load_session

    if not isinstance(config, ReportConfig):
        raise ValueError(f"config: expected a ReportConfig, got {type(config).__name__}")
    results = [_load(result, "result")]
    if compare is not None:
        results.append(_load(compare, "compare"))
    session = load_session(results[0].session_path())
    meta = [f"session {session.name!r} ({session.folder}); {len(session.cameras)} cameras, {len(session.imus)} IMUs"]
    if len(results) > 1 and Path(results[1].session_path()).resolve() != Path(results[0].session_path()).resolve():
        log.warning("the compared results come from different sessions: %s, %s", results[0].session_path(),
                    results[1].session_path())
        meta.append(f"note: the comparison comes from another session ({results[1].session_path()}); synchronisation, "
                    "calibration, ground truth and overlays are the first result's session's")
    labels = _labels(results)
    entries = [_evaluate(r, lab) for r, lab in zip(results, labels)]
    truth = _truth(session)
    meta.append(f"vimocap {__version__}; units: seconds, metres, radians (shown in degrees and millimetres); "
                "world Z up")
    sections = [_summary(entries), _sync(session, truth, config), _calibration(session, entries, truth),
                _validation(entries), _images(entries), _joints(entries), _angles(entries, truth)]
    ov_section, ov_info = _overlays(session, entries, config)
    sections.append(ov_section)
    data = {"format": "vimocap.report", "version": 1,
            "results": [{"label": e.label, "folder": str(e.result.folder) if e.result.folder else None,
                         "evaluation": {k: v for k, v in e.evaluation.items() if k != "per_frame"},
                         "error": e.error} for e in entries],
            "overlays": ov_info}
    title = f"vimocap report: {' vs '.join(labels)}"
    return H.page(title, meta, sections, _clean(data))


def write_report(result_folder, out=None, compare=None, config: ReportConfig = ReportConfig()) -> Path:
    """Write the report of ``result_folder`` (and ``compare``, a second RESULT) to ``out``
    (default ``RESULT/report.html``), atomically; returns its path."""
    result = _load(result_folder, "result")
    if out is None:
        if result.folder is None:
            raise ValueError("out: give the output file (the result has no folder)")
        out = Path(result.folder) / DEFAULT_NAME
    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"out: {out}: expected an .html file")
    if out.is_dir():
        raise ValueError(f"out: {out} is a folder; expected an .html file")
    text = build_report(result, compare, config)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic_bytes(out, text.encode("utf-8"))
    log.info("wrote report %s (%.1f kB)", out, out.stat().st_size / 1000.0)
    return out
