"""The HTML report of a tracking result (``vimocap report RESULT``; docs/report.md).

:func:`write_report` writes one self-contained HTML file (inline CSS, plots as inline PNG) with
the summary, synchronisation, calibration, validation and joint errors, joint angles over time
and the tracked model drawn onto a few camera frames; ``compare`` adds a second result.
"""

from vimocap.report.builder import DEFAULT_NAME, ReportConfig, build_report, write_report

__all__ = ["DEFAULT_NAME", "ReportConfig", "build_report", "write_report"]
