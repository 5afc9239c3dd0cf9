"""Synchronise a session folder: cameras by audio, the IMU clock by claps; store the result.

``sync_session`` reads every camera's audio from its video, solves the camera offsets
(:func:`vimocap.sync.sync_audio`), finds the claps in the reference camera's audio and in
the IMUs' accelerometers, matches them for the IMU clock offset and writes the
``[sync]`` section of ``session.toml`` atomically. With a known sound-source position
(``source_position``, metres in W) the propagation delays to the calibrated cameras are
removed; without it the offsets are acoustic (they include the sound's travel time,
about 3 ms per metre of path difference).

Convention: ``t_ref = t_k + offset_k`` for camera k and ``t_ref = t_imu + imu_offset``.
"""

from __future__ import annotations

import logging

import numpy as np

from vimocap.sync.audio_io import read_audio
from vimocap.sync.audio_sync import sync_audio
from vimocap.sync.clap import detect_accel_claps, detect_audio_claps, match_claps, merge_imu_claps
from vimocap.sync.offsets import SPEED_OF_SOUND

log = logging.getLogger(__name__)

__all__ = ["sync_session"]


def sync_session(folder, *, source_position=None, speed_of_sound_m_s: float = SPEED_OF_SOUND,
                 clap_sensors: list[str] | None = None, write: bool = True):
    """Synchronise the session in ``folder``; returns the stored :class:`SyncResults`.

    clap_sensors: IMU names whose accelerometers show the clap (default: every IMU with an
    accelerometer; detections on one clock are merged). Raises ValueError naming the file
    when a video has no audio, or when no clap is found in the audio or the IMUs.
    """
    from vimocap.io import read_imu
    from vimocap.session.format import SyncResults
    from vimocap.session.io import load_cameras, load_session, update_sync

    session = load_session(folder)
    names = [c.name for c in session.cameras]
    videos = [str(session.path(c.video)) for c in session.cameras]
    kwargs: dict = {}
    cam_pos = None
    if source_position is not None:
        src = np.asarray(source_position, dtype=np.float64)
        if src.shape != (3,) or not np.all(np.isfinite(src)):
            raise ValueError(f"source_position: expected 3 finite numbers (metres in W), got {source_position!r}")
        cams = load_cameras(session)
        cam_pos = np.stack([c.center_W for c in cams])
        kwargs = {"camera_positions": cam_pos, "source_position": src, "speed_of_sound_m_s": speed_of_sound_m_s}
    audio = sync_audio(videos, names=names, **kwargs)
    offsets = {n: float(audio.offsets[n]) for n in names}
    drifts = {n: float(audio.drift_ppm[n]) * 1e-6 for n in names}

    # claps: onsets on the reference camera's own timeline = the session timeline
    ref_track = read_audio(videos[0])
    audio_claps = detect_audio_claps(ref_track.samples, ref_track.rate, t0=ref_track.t0)
    if audio_claps.size == 0:
        raise ValueError(f"{videos[0]}: no clap found in the reference camera's audio")
    delay = 0.0
    if cam_pos is not None:
        delay = float(np.linalg.norm(cam_pos[0] - src)) / speed_of_sound_m_s
    imu_claps, support = _imu_claps(session, clap_sensors, read_imu)
    strength = _onset_strength(ref_track, audio_claps)
    audio_sel, imu_sel = _associate(audio_claps - delay, strength, imu_claps, support)
    clap = match_claps(audio_claps[audio_sel], imu_claps[imu_sel], propagation_delay=delay)
    result = SyncResults(
        reference=names[0],
        camera_offsets=offsets,
        imu_offset=float(clap.offset),
        camera_drifts=drifts,
        method="audio cross-correlation + clap" + (" (propagation removed)" if cam_pos is not None else " (acoustic)"),
        details={
            "confidence": {n: float(audio.confidence[n]) for n in names},
            # the confidence over what decorrelated copies of the tracks reach (1: chance)
            "significance": {n: float(audio.significance[n]) for n in names
                             if np.isfinite(audio.significance.get(n, np.nan))},
            "claps_audio": int(clap.n_audio),
            "claps_imu": int(clap.n_imu),
            "clap_rms_s": float(clap.rms),
            "imu_drift_ppm": float(clap.drift_ppm),
        },
    )
    if write:
        update_sync(session.folder, result)
    log.info("synchronised %s: cameras %s, IMU offset %.4f s", session.name, offsets, result.imu_offset)
    return result


#: Segments whose sensors see a clap: the arms swing the hands together, the rest barely moves.
CLAP_SEGMENT_WORDS = ("arm", "hand", "wrist")
#: Seconds within which an audio clap and an IMU clap match.
MATCH_TOL = 0.05


def _detect(session, imus, read_imu) -> list:
    out = []
    for imu in imus:
        rec = read_imu(session.path(imu.data))
        if rec.acc is None:
            continue
        try:
            out.append(detect_accel_claps(rec.t, rec.acc))
        except ValueError as exc:
            log.info("no clap in %s: %s", imu.name, exc)
    return out


def _seen(per_imu: list, t: float, tol: float = 0.03) -> int:
    return int(sum(np.any(np.abs(np.asarray(d) - t) <= tol) for d in per_imu))


def _imu_claps(session, clap_sensors, read_imu) -> tuple[np.ndarray, np.ndarray]:
    """Clap times on the IMU clock and how many clap sensors saw each.

    A clap must be seen by at least two clap sensors (one if only one has data) and by at
    most a third of the other sensors: an event every sensor sees (a landing, a knock on the
    whole rig, the end of a recording) is not a clap.
    """
    if clap_sensors is not None:
        chosen = [i for i in session.imus if i.name in set(clap_sensors)]
        missing = set(clap_sensors) - {i.name for i in chosen}
        if missing:
            raise ValueError(f"clap_sensors: no IMU named {sorted(missing)} in the session")
    else:
        chosen = [i for i in session.imus if any(w in i.segment for w in CLAP_SEGMENT_WORDS)] or list(session.imus)
    others = [i for i in session.imus if i not in chosen]
    per_imu = _detect(session, chosen, read_imu)
    if not per_imu:
        raise ValueError("IMUs: no accelerometer data in the clap sensors " + ", ".join(i.name for i in chosen))
    per_other = _detect(session, others, read_imu)
    merged = merge_imu_claps(per_imu)
    need = min(2, len(per_imu))
    support = np.array([_seen(per_imu, t) for t in merged], dtype=np.float64)
    # whole-body events reach the other segments within a few samples of each other
    elsewhere = np.array([_seen(per_other, t, tol=0.1) for t in merged], dtype=np.float64)
    keep = (support >= need) & (elsewhere <= max(len(per_other), 1) / 3.0)
    if not keep.any():
        raise ValueError("IMUs: no clap seen by " + ("two clap sensors at once" if need == 2 else "the clap sensor")
                         + " and not by the rest of the body")
    return merged[keep], support[keep]


def _onset_strength(track, onsets: np.ndarray) -> np.ndarray:
    """Peak of the absolute first difference in the 10 ms after each onset (claps are sharp)."""
    x = np.asarray(track.samples, dtype=np.float64)
    d = np.abs(np.diff(x, prepend=x[:1]))
    out = np.empty(onsets.size)
    for k, t in enumerate(onsets):
        i0 = int(max(0, round((t - track.t0) * track.rate)))
        i1 = int(min(d.size, i0 + max(1, round(0.01 * track.rate))))
        out[k] = d[i0:i1].max() if i1 > i0 else 0.0
    return out


def _associate(audio_t: np.ndarray, strength: np.ndarray, imu_t: np.ndarray, support: np.ndarray):
    """Pick the clock offset hypothesis whose matched claps are the loudest and the most seen.

    Score: the sum over matched pairs of ``(audio strength / max)^2 * (IMU support / max)``, so
    a real clap (the sharpest sound, seen by every hand sensor) outweighs speech or footstep
    onsets that line up with walking impacts by chance. Only onsets of at least 30 % of the
    sharpest vote, anchor hypotheses or enter the pairs (a speech onset that happens to line up
    with a punch must not pull the fit); among equal scores the earliest IMU event wins, as the
    protocol claps at the start. Returns the matched indices.
    """
    rel = (strength / max(float(strength.max()), 1e-300)) ** 2 if strength.size else strength
    # onsets under 30 % of the sharpest (speech, steps) do not vote
    rel = np.where(rel >= 0.09, rel, 0.0)
    rel_imu = support / max(float(support.max()), 1e-300)
    best = None
    voting = np.flatnonzero(rel > 0)
    for i, ta in enumerate(audio_t):
        if rel[i] <= 0:
            continue  # a weak onset neither anchors a hypothesis nor enters the fit
        for ti in imu_t:  # in time order: among equal scores the earliest IMU event wins (clap first)
            off = ta - ti
            a_idx, i_idx = [], []
            for j, tj in enumerate(imu_t):
                k = int(voting[np.argmin(np.abs(audio_t[voting] - (tj + off)))])
                if abs(audio_t[k] - (tj + off)) <= MATCH_TOL and k not in a_idx:
                    a_idx.append(k)
                    i_idx.append(j)
            score = float(np.sum(rel[a_idx] * rel_imu[i_idx]))
            if best is None or score > best[0]:
                best = (score, a_idx, i_idx)
    if best is None:  # no IMU clap, or no onset strong enough: nothing matched (match_claps says so)
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.array(best[1], dtype=np.int64), np.array(best[2], dtype=np.int64)
