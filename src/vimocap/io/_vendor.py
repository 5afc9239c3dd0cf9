"""Which vendor wrote a delimited export with a ``SampleTimeFine`` column: Xsens MT Manager or Movella DOT.

Both name their clock ``SampleTimeFine`` but count it differently (MT Manager: 10 kHz ticks;
DOT: microseconds) and write the gyro in different units (rad/s; deg/s), so taking one for the
other gives a rate 100 times off and a gyro 57 times off. The column names and the preamble tell
them apart: MT Manager writes ``//`` header lines and names such as ``Quat_q0``, ``Roll``,
``Mat[1][1]``, ``StatusWord``, ``UTC_Nano``, ``FreeAcc_E``; the DOT app writes ``Key:,value``
metadata lines and ``Quat_W``, ``Euler_X``, ``dq_W``, ``FreeAcc_X``, ``Status``. A file with
neither (only counters, acc and gyro, no preamble) is ambiguous and the caller must be told.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

__all__ = ["XSENS_ONLY_COLUMNS", "DOT_ONLY_COLUMNS", "sample_time_fine_vendor", "vendor_from_head"]

#: Column names only MT Manager writes (case-sensitive: DOT writes ``Quat_W``, MT Manager ``Quat_w``/``Quat_q0``).
XSENS_ONLY_COLUMNS = frozenset({
    "Counter", "Quat_q0", "Quat_w", "Roll", "Pitch", "Yaw", "Mat[1][1]", "StatusWord", "StatusByte", "UTC_Nano",
    "UTC_Year", "SampleTimeCoarse", "VelInc_X", "OriInc_q0", "FreeAcc_E", "Temperature", "Pressure",
})
#: Column names only the Movella DOT app writes.
DOT_ONLY_COLUMNS = frozenset({"Quat_W", "Euler_X", "dq_W", "dv[1]", "FreeAcc_X", "Status"})
_DOT_META_RE = re.compile(r"^[A-Za-z][A-Za-z ]*:\s*[,;]")
_SPLIT_RE = re.compile(r"[\t,;]| +")


def sample_time_fine_vendor(names: Sequence[str], preamble: Sequence[str]) -> str:
    """``"xsens_txt"``, ``"movella_dot"`` or ``"ambiguous"`` for an export with these column names.

    names: the column-name line's names. preamble: the lines before it (header/metadata).
    A file whose evidence points both ways is ``"ambiguous"`` too.
    """
    xsens = any(ln.lstrip().startswith("//") for ln in preamble) or bool(XSENS_ONLY_COLUMNS.intersection(names))
    dot = any(_DOT_META_RE.match(ln.strip()) for ln in preamble) or bool(DOT_ONLY_COLUMNS.intersection(names))
    if xsens == dot:
        return "ambiguous"
    return "xsens_txt" if xsens else "movella_dot"


def vendor_from_head(head: str) -> str | None:
    """:func:`sample_time_fine_vendor` of the first ``SampleTimeFine`` column line in ``head`` (the
    start of a file), or None when there is none."""
    lines = head.splitlines()
    for k, line in enumerate(lines[:300]):
        names = [n.strip() for n in _SPLIT_RE.split(line.strip())]
        if "SampleTimeFine" in names:
            return sample_time_fine_vendor(names, lines[:k])
    return None
