"""Synchronise K cameras (or recorders) by their audio: :func:`sync_audio`.

Convention: a file's ``offset`` is the time to ADD to its own timestamps to place them on the
first (reference) file's timeline; a file that started recording 2 s AFTER the first has offset
+2.0. With clock drift, ``t_ref = t + offset + drift * t`` for a timestamp ``t`` of that file
(``drift_ppm = 1e6 * drift``; positive: its clock runs slow against the reference's).

This is the library entry point behind ``vimocap sync audio``; a session loader can call
``sync_audio(list_of_video_paths)`` and store ``result.to_dict()``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path

import numpy as np

from vimocap._validate import check_positive
from vimocap.sync.audio_io import AudioTrack, as_track, read_audio
from vimocap.sync.offsets import (SPEED_OF_SOUND, PairMeasurement, propagation_delays, remove_propagation,
                                  solve_offsets, speed_of_sound)
from vimocap.sync.pairwise import PairOptions, pair_offset, prepare_track

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PairRecord:
    """One pairwise measurement: ``t_a = t_b + offset + drift * t_b`` (file timelines, s).

    ``offset``/``drift_ppm`` are clock values (propagation delay removed where positions were
    given); ``confidence`` the peak-to-sidelobe ratio; ``method`` ``"plain"`` or ``"onsets"``;
    ``accepted`` False when the consistency check rejected it or it found no match;
    ``null_psr`` the PSR decorrelated copies reach (:func:`vimocap.sync.pairwise.null_psr`) and
    ``significance`` ``confidence / null_psr`` (about 1: chance; NaN: not computed).
    """

    a: str
    b: str
    offset: float
    drift_ppm: float
    confidence: float
    method: str
    accepted: bool
    null_psr: float = float("nan")
    significance: float = float("nan")


@dataclass(frozen=True)
class AudioSyncResult:
    """Offsets of K files on the reference (first) file's timeline.

    ``reference``: the reference file's name; ``names``: every file, in input order;
    ``offsets``/``drift_ppm``/``confidence``: per file (s / ppm / the best PSR of its accepted
    pairs; the reference: its best pair); ``pairs``: every pairwise measurement;
    ``rejected``: ``(a, b)`` names of pairs left out; ``rate``: the common analysis rate, Hz;
    ``significance``: per file, the significance (PSR over the decorrelated copies' PSR) of the
    accepted pair that gave its confidence: what the confidence means (1: chance).
    """

    reference: str
    names: list[str]
    offsets: dict[str, float]
    drift_ppm: dict[str, float]
    confidence: dict[str, float]
    pairs: list[PairRecord] = field(default_factory=list)
    rejected: list[tuple[str, str]] = field(default_factory=list)
    rate: float = float("nan")
    significance: dict[str, float] = field(default_factory=dict)

    def to_reference(self, name: str, t):
        """Map timestamps ``t`` (s) of file ``name`` onto the reference timeline."""
        t = np.asarray(t, dtype=np.float64)
        return t + self.offsets[name] + 1e-6 * self.drift_ppm[name] * t

    def to_dict(self) -> dict:
        """JSON-ready: reference, offsets, confidence, drift_ppm, pairs, rejected, rate."""
        def num(x):
            return None if not np.isfinite(x) else float(x)

        return {
            "reference": self.reference,
            "offsets": {k: num(v) for k, v in self.offsets.items()},
            "confidence": {k: num(v) for k, v in self.confidence.items()},
            "drift_ppm": {k: num(v) for k, v in self.drift_ppm.items()},
            "significance": {k: num(v) for k, v in self.significance.items()},
            "pairs": [{"a": p.a, "b": p.b, "offset": num(p.offset), "drift_ppm": num(p.drift_ppm),
                       "confidence": num(p.confidence), "method": p.method, "accepted": p.accepted,
                       "null_psr": num(p.null_psr), "significance": num(p.significance)}
                      for p in self.pairs],
            "rejected": [list(r) for r in self.rejected],
            "rate": num(self.rate),
            "convention": "t_reference = t_file + offset + drift_ppm * 1e-6 * t_file",
        }


def _load(sources, names) -> list[AudioTrack]:
    if isinstance(sources, (str, Path, AudioTrack)) or (isinstance(sources, tuple) and len(sources) == 2
                                                         and np.ndim(sources[1]) == 0 and np.ndim(sources[0]) > 0):
        raise ValueError("files_or_arrays: expected a list of at least 2 files, tracks or (samples, rate) pairs, "
                         "got a single one")
    sources = list(sources)
    if len(sources) < 2:
        raise ValueError(f"files_or_arrays: expected at least 2 recordings, got {len(sources)}")
    if names is not None and len(names) != len(sources):
        raise ValueError(f"names: expected {len(sources)} names, got {len(names)}")
    tracks = []
    for k, src in enumerate(sources):
        label = names[k] if names is not None else None
        if isinstance(src, AudioTrack):
            tr = src
        elif isinstance(src, (str, Path)):
            tr = read_audio(src)
        elif isinstance(src, (tuple, list)) and len(src) in (2, 3):
            tr = as_track(src[0], src[1], t0=src[2] if len(src) == 3 else 0.0, name=label or f"track{k}")
        else:
            raise ValueError(f"files_or_arrays[{k}]: expected a path, an AudioTrack or (samples, rate[, t0]), "
                             f"got {type(src).__name__}")
        if label is not None and tr.name != label:
            tr = AudioTrack(tr.samples, tr.rate, tr.t0, label, tr.channels)
        tracks.append(tr)
    seen = set()
    for tr in tracks:
        if tr.name in seen:
            raise ValueError(f"names: expected unique names, got {tr.name!r} twice")
        seen.add(tr.name)
    return tracks


def sync_audio(files_or_arrays, *, rate: float | None = None, names: list[str] | None = None,
               options: PairOptions | None = None, max_offset: float | None = None, drift: bool = True,
               camera_positions=None, source_position=None, speed_of_sound_m_s: float | None = None,
               temperature_c: float | None = None, reject_tol: float = 1e-3, strict: bool = True) -> AudioSyncResult:
    """Offsets (and clock drifts) of K recordings from their audio; the first is the reference.

    ``files_or_arrays``: paths (video files via PyAV, recorder files via soundfile), :class:`AudioTrack`
    objects or ``(samples, rate)`` / ``(samples, rate, t0)`` tuples (``samples`` ``(n,)`` or
    ``(n, channels)``). ``rate``: common analysis rate, Hz (default: the lowest of the tracks').
    ``max_offset``: largest ``|offset|`` to search, s. ``drift``: estimate linear clock drift.
    ``camera_positions`` ``(K, 3)`` m and ``source_position`` ``(3,)`` m: remove the sound's
    propagation delay ``|x_cam - x_src| / c`` (``c`` = ``speed_of_sound_m_s``, or from
    ``temperature_c``, or 343 m/s). ``reject_tol`` (s): pairs disagreeing by more are rejected.
    ``strict``: raise ``ValueError`` naming a file that cannot be synchronised (silent, no match);
    otherwise its offset is NaN.

    Returns an :class:`AudioSyncResult`; see the module's convention for the sign.
    """
    tracks = _load(files_or_arrays, names)
    opt = options or PairOptions()
    if max_offset is not None or not drift:
        from dataclasses import replace

        opt = replace(opt, max_offset=opt.max_offset if max_offset is None else check_positive(max_offset, "max_offset"),
                      drift=opt.drift and drift)
    common = min(t.rate for t in tracks) if rate is None else check_positive(rate, "rate")
    n = len(tracks)
    # each track resampled once, straight to the analysis rate, and shared by all its pairs
    prepared = [prepare_track(t, opt, rate=common) for t in tracks]
    pairs, meas = [], []
    for i, j in combinations(range(n), 2):
        r = pair_offset(prepared[i], prepared[j], opt)
        log.info("%s <- %s: offset %.6f s, drift %.2f ppm, PSR %.1f (%s; decorrelated copies reach %.1f)",
                 tracks[i].name, tracks[j].name, r.offset, r.drift_ppm, r.confidence, r.method, r.null_psr)
        pairs.append(r)
        ok = r.ok and r.confidence >= opt.min_psr
        meas.append(PairMeasurement(i, j, r.offset if ok else float("nan"), r.drift, r.confidence if ok else 0.0))
    if (camera_positions is None) != (source_position is None):
        raise ValueError("camera_positions, source_position: expected both or neither, got only one")
    if camera_positions is not None:
        c = SPEED_OF_SOUND
        if speed_of_sound_m_s is not None:
            c = check_positive(speed_of_sound_m_s, "speed_of_sound_m_s")
        elif temperature_c is not None:
            c = speed_of_sound(temperature_c)
        delays = propagation_delays(camera_positions, source_position, c)
        if delays.shape[0] != n:
            raise ValueError(f"camera_positions: expected {n} positions (one per file), got {delays.shape[0]}")
        meas = remove_propagation(meas, delays)
    offsets, drifts, accepted, rejected = solve_offsets(n, meas, reference=0, reject_tol=reject_tol)
    acc_keys = {(p.i, p.j) for p in accepted}
    conf = np.zeros(n)
    signif = np.full(n, np.nan)
    by_pair = {(m.i, m.j): r for m, r in zip(meas, pairs)}
    for p in accepted:
        for k in (p.i, p.j):
            if p.confidence >= conf[k]:
                conf[k] = p.confidence
                signif[k] = by_pair[(p.i, p.j)].significance
    nm = [t.name for t in tracks]
    bad = [k for k in range(n) if not np.isfinite(offsets[k])]
    if bad and strict:
        why = []
        for k in bad:
            best = max((m.confidence for m, r in zip(meas, pairs) if k in (m.i, m.j)), default=0.0)
            best_raw = max((r.confidence for m, r in zip(meas, pairs) if k in (m.i, m.j)), default=0.0)
            silent = not np.any(tracks[k].samples != tracks[k].samples[0])
            chance = [r for m, r in zip(meas, pairs) if k in (m.i, m.j) and r.confidence >= opt.min_psr
                      and r.significance < opt.min_significance]
            reason = "the track is silent" if silent else (
                f"its best peak (PSR {chance[0].confidence:.1f}) is no higher than decorrelated copies of the "
                f"tracks reach (PSR {chance[0].null_psr:.1f}; need {opt.min_significance:g} times that): "
                f"unrelated sound, noise or dither, not the same scene"
                if best == 0 and chance else
                f"no reliable match (best peak-to-sidelobe ratio {best_raw:.1f}, need >= {opt.min_psr:g})"
                if best == 0 else "its pairs disagree with the others")
            why.append(f"{nm[k]}: cannot be synchronised to {nm[0]}: {reason}")
        raise ValueError("; ".join(why))
    for k in range(1, n):
        if np.isfinite(offsets[k]) and signif[k] < opt.warn_significance:
            log.warning("%s: its audio match with the others stands only %.1f times above what decorrelated "
                        "copies reach (PSR %.1f): its offset %.6f s may be wrong (a reverberant room, little "
                        "shared sound); check it, e.g. with a clap heard by every camera", nm[k], signif[k],
                        conf[k], offsets[k])
    records = [PairRecord(nm[m.i], nm[m.j], m.offset, 1e6 * m.drift, r.confidence, r.method,
                          (m.i, m.j) in acc_keys, r.null_psr, r.significance) for m, r in zip(meas, pairs)]
    rej = [(nm[p.i], nm[p.j]) for p in rejected]
    return AudioSyncResult(nm[0], nm, {nm[k]: float(offsets[k]) for k in range(n)},
                           {nm[k]: float(1e6 * drifts[k]) for k in range(n)}, {nm[k]: float(conf[k]) for k in range(n)},
                           records, rej, float(common), {nm[k]: float(signif[k]) for k in range(n)})
