"""Synthetic capture sessions: cameras with audio, body-worn IMUs, calibration and ground truth.

:func:`synthesize` (:mod:`vimocap.synth.generate`) puts it together from one module per job:
:mod:`~vimocap.synth.clips` (motion clips), :mod:`~vimocap.synth.motion` (the clap prelude and
the clip on the scene timeline), :mod:`~vimocap.synth.rig` (cameras, ``R_WI``),
:mod:`~vimocap.synth.scene` (images and masks), :mod:`~vimocap.synth.audio` (soundtrack and
per-camera audio), :mod:`~vimocap.synth.imus` (sensor signals and files) and
:mod:`~vimocap.synth.video` (H.264 + AAC encoding); with ``body="human"`` a MakeHuman person:
:mod:`~vimocap.synth.retarget` (clip -> rig), :mod:`~vimocap.synth.human` (its images) and
:mod:`~vimocap.synth.skin_imus` (IMUs on its skin).
"""

from vimocap.synth.clips import BUILTIN_CLIPS, Motion, builtin_clip_names, builtin_clip_path, resolve_motion
from vimocap.synth.generate import REFERENCE_CAMERA, SynthConfig, synthesize

__all__ = ["SynthConfig", "synthesize", "REFERENCE_CAMERA", "BUILTIN_CLIPS", "Motion", "builtin_clip_names",
           "builtin_clip_path", "resolve_motion"]
