"""Viewing results: a tracking result as a rerun recording (``vimocap view``, :mod:`vimocap.view.rerun_writer`).

rerun-sdk is optional (``pip install 'vimocap[view]'``); it is imported only when a recording is written.
"""

from vimocap.view.rerun_writer import FRAME_TIMELINE, TIMELINE, ViewConfig, write_recording

__all__ = ["FRAME_TIMELINE", "TIMELINE", "ViewConfig", "write_recording"]
