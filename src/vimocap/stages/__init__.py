"""Stages: the workflows over a session folder, above the algorithm packages.

Each stage reads what it needs from the session (through :mod:`vimocap.session`), calls the
algorithms on arrays (:mod:`vimocap.sync`, :mod:`vimocap.perception`, :mod:`vimocap.calibration`,
:mod:`vimocap.tracking`) and writes its result back atomically:

- :mod:`vimocap.stages.sync`: cameras by their audio, IMUs by the clap (``[sync]``).
- :mod:`vimocap.stages.source`: where the clap was, from the videos (the propagation delay).
- :mod:`vimocap.stages.detect`: masks and keypoints from the raw videos (``vimocap detect``).
- :mod:`vimocap.stages.calibrate`: ``R_WI`` and ``R_BS`` (``vimocap calibrate SESSION``).
- :mod:`vimocap.stages.track`: a RESULT folder (``vimocap track``).

The pipeline, the demo, batch and the CLI compose these; the packages below never import them
(docs/design.md, "Layers"; ``tests/test_layers.py`` checks it).
"""
