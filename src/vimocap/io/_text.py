"""Strict parsing of delimited numeric text, and atomic file writing, shared by the text readers.

Every error is a ValueError that starts with the file name and, for data, names the 1-based
line and the column. Numbers must look like numbers (``-1.5``, ``2e-3``): Python's ``float``
would also accept ``nan``, ``inf`` and ``1_000``, which in a data file mean corruption. A reader
that documents a dropout policy may ask for missing values (``NaN`` or an empty field) to be
returned as NaN (``missing=True``); ``inf`` and the rest stay errors.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["NUMBER", "FILE_QUAT_TOL", "WHITESPACE", "read_lines", "parse_numeric_rows", "parse_number",
           "numbers_to_array", "as_integers", "find_group", "split_fields", "normalise_quaternions", "write_text_atomic"]

#: Quaternions in a file may be this far from unit length (rounding in the export); further is corruption.
FILE_QUAT_TOL = 0.01

#: One decimal number: optional sign, ASCII digits with an optional fraction, optional exponent
#: (``\d`` would also match other scripts' digits, which ``float`` accepts too).
NUMBER = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_NUMBER_RE = re.compile(r" *(" + NUMBER + r") *")
_MANY_RE = re.compile(r"(?: *" + NUMBER + r" *\n)* *" + NUMBER + r" *")
#: A missing value where a reader allows one: ``NaN`` (any case, optional sign) or nothing.
_MISSING_RE = re.compile(r" *(?:[+-]?[nN][aA][nN])? *")
#: ``delimiter`` value for space-separated files: fields are separated by runs of spaces.
WHITESPACE = " "


def read_lines(path: str | os.PathLike, *, require_final_newline: bool = False) -> list[str]:
    """The file's lines without line endings (``\\n`` or ``\\r\\n``); line ``k`` (1-based) is ``[k - 1]``.

    Raises FileNotFoundError/OSError when the file cannot be read and ValueError when it is empty
    or, with ``require_final_newline`` (device exports end every line), when the last line has no
    line ending: the file was cut short, possibly inside a number that would still parse.
    Bytes that are not UTF-8 become U+FFFD, which no number matches, so they are reported where
    they matter (in data) and ignored in free-text header lines.
    """
    data = Path(path).read_bytes()
    if not data.strip():
        raise ValueError(f"{path}: empty file")
    if require_final_newline and not data.endswith(b"\n"):
        last = data.count(b"\n") + 1
        raise ValueError(f"{path}: line {last}: the file ends inside this line (no line ending): cut short? "
                         "(if the file is complete, end its last line with a newline)")
    text = data.decode("utf-8-sig", errors="replace")
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [ln[:-1] if ln.endswith("\r") else ln for ln in lines]


def parse_number(field: str, *, path, lineno: int, column: str) -> float:
    """Parse one field strictly; ValueError names the file, line and column."""
    m = _NUMBER_RE.fullmatch(field)
    if m is None:
        raise ValueError(f"{path}: line {lineno}, column {column!r}: expected a number, got {field!r}")
    value = float(m.group(1))
    if not np.isfinite(value):
        raise ValueError(f"{path}: line {lineno}, column {column!r}: number {field!r} is out of range")
    return value


def split_fields(line: str, delimiter: str) -> list[str]:
    """The fields of one line; :data:`WHITESPACE` splits on runs of spaces and tabs (aligned
    columns), any other delimiter on each occurrence (so an empty field stays a field)."""
    if delimiter == WHITESPACE:
        return line.split()
    return line.split(delimiter)


def _split(line: str, delimiter: str, ncols: int, trailing_delimiter: bool = True) -> list[str]:
    fields = split_fields(line, delimiter)
    # exporters (Xsens MT Manager, some CSV writers) end every line with one extra delimiter; it is
    # dropped whatever the count, so a line missing a value before it cannot pass as complete. In a
    # file whose lines do not end so, an empty last field is a (missing) value: only one beyond the
    # last column is dropped
    if len(fields) > 1 and fields[-1].strip(" ") == "" and (trailing_delimiter or len(fields) == ncols + 1):
        fields.pop()
    return fields


def numbers_to_array(path, flat: list[str], where, *, missing: bool = False) -> np.ndarray:
    """Convert number strings to float64 in one pass, strictly.

    flat: the fields, in order. where: ``where(i) -> (1-based line, column name)`` of field ``i``,
    called only to word an error. missing: return ``NaN`` (any case) and empty fields as NaN
    instead of raising (the caller then applies its dropout policy). Raises ValueError naming the
    file, line and column of the first field that is not a decimal number or is out of range
    (``1e999``).
    """
    if not flat:
        return np.empty(0, dtype=np.float64)
    if missing:
        gone = np.array([_MISSING_RE.fullmatch(f) is not None for f in flat], dtype=bool)
        if np.any(gone):
            present = [f for f, g in zip(flat, gone) if not g]
            index = np.flatnonzero(~gone)
            out = np.full(len(flat), np.nan)
            out[index] = numbers_to_array(path, present, lambda i: where(int(index[i])))
            return out
    # one regex pass over all fields (C speed); on failure find the first bad field for the message
    if any("\n" in f for f in flat) or _MANY_RE.fullmatch("\n".join(flat)) is None:
        for i, f in enumerate(flat):
            if _NUMBER_RE.fullmatch(f) is None:
                lineno, column = where(i)
                raise ValueError(f"{path}: line {lineno}, column {column!r}: expected a number, got {f!r}")
    out = np.array(flat, dtype=np.str_).astype(np.float64)
    if not np.all(np.isfinite(out)):
        lineno, column = where(int(np.argmax(~np.isfinite(out))))
        raise ValueError(f"{path}: line {lineno}, column {column!r}: number is out of range")
    return out


def parse_numeric_rows(path, rows: Sequence[tuple[int, str]], names: Sequence[str], use: Sequence[int],
                       delimiter: str, *, missing: bool = False, trailing_delimiter: bool = True) -> np.ndarray:
    """Parse data lines into a float array.

    rows: ``(1-based line number, text)`` of each data line. names: all column names (the
    header), so every line must have ``len(names)`` fields (one trailing empty field is
    allowed). use: the column indices to return, in order. delimiter: the separator, or
    :data:`WHITESPACE`. missing: see :func:`numbers_to_array`. trailing_delimiter: the lines end
    with one extra delimiter (the column-name line does), always dropped; False: an empty last
    field is a value. Returns (len(rows), len(use)).
    Raises ValueError naming the file, the line and the column for a wrong field count, a
    non-numeric or an out-of-range value.
    """
    ncols = len(names)
    use = list(use)
    flat: list[str] = []
    for lineno, line in rows:
        fields = _split(line, delimiter, ncols, trailing_delimiter)
        if len(fields) != ncols:
            raise ValueError(f"{path}: line {lineno}: expected {ncols} fields separated by {delimiter!r}, "
                             f"got {len(fields)}")
        flat.extend([fields[k] for k in use])
    if not use:
        return np.empty((len(rows), 0), dtype=np.float64)

    def where(i: int) -> tuple[int, str]:
        return rows[i // len(use)][0], names[use[i % len(use)]]

    return numbers_to_array(path, flat, where, missing=missing).reshape(len(rows), len(use))


def find_group(path, names: Sequence[str], group: Sequence[str], lineno: int) -> list[int] | None:
    """Indices of the columns ``group`` (e.g. ``Acc_X, Acc_Y, Acc_Z``) in ``names``; None if none is
    there; ValueError (naming the line of the column names) if only some are."""
    present = [g for g in group if g in names]
    if not present:
        return None
    if len(present) != len(group):
        missing = [g for g in group if g not in names]
        raise ValueError(f"{path}: line {lineno}: incomplete column group {tuple(group)}: missing {missing}")
    return [list(names).index(g) for g in group]


def as_integers(values: np.ndarray, *, path, linenos: Sequence[int], column: str) -> np.ndarray:
    """Float column -> int64, rejecting fractions and values beyond 2^53 (ValueError with the line)."""
    ok = (values == np.round(values)) & (np.abs(values) < 2.0**53)
    if not np.all(ok):
        i = int(np.argmax(~ok))
        raise ValueError(f"{path}: line {linenos[i]}, column {column!r}: expected an integer, got {values[i]!r}")
    return values.astype(np.int64)


def normalise_quaternions(q: np.ndarray, *, path, linenos: Sequence[int], column: str,
                          tol: float = FILE_QUAT_TOL) -> np.ndarray:
    """(N, 4) quaternions read from a file -> unit length; ValueError (with the line) if one is
    further than ``tol`` from unit length (a zero, a lost digit, a flipped sign of an exponent)."""
    norm = np.linalg.norm(q, axis=1)
    bad = ~(np.abs(norm - 1.0) <= tol)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{path}: line {linenos[i]}, column {column!r}: quaternion norm {norm[i]:.6g} is not 1 "
                         f"(within {tol:g}): not a unit quaternion")
    return q / norm[:, None]


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, line endings as given) to ``path`` through a temporary file in the
    same folder and ``os.replace``: readers never see a half-written file."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
