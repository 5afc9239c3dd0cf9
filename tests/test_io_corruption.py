"""Every reader fed truncated and corrupted files (property-based).

Each corrupted file must either raise ValueError naming the file (and the line, where a data line
was damaged) or return a recording whose data differ from the original only where the damage is:
no other exception type, no crash, no silently shifted or rescaled data. Times and rates are not
compared (a flipped digit in a header's sample rate is indistinguishable from a real rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vimocap.io import (
    fuse_orientations,
    read_c3d_imu,
    read_movella_dot_csv,
    read_opensense_sto,
    read_xsens_txt,
    write_opensense_sto,
)

FIELDS = ("acc", "gyr", "mag", "q_IS_wxyz")
JUNK = ["abc", "nan", "inf", "-inf", "1_0", "", " ", "--1", "1e999", "0x10", "1.2.3", "\u0661", "1e", "+", "."]


@dataclass(repr=False)
class Case:
    name: str
    data: bytes
    reader: object
    suffix: str
    delimiter: str | None  # None for binary
    first_data_line: int  # 1-based
    used: tuple[int, ...]  # column indices the reader uses (for the sto: all)
    original: object = None

    def __repr__(self) -> str:
        return f"Case({self.name!r})"


def _read_sto(path):
    return next(iter(read_opensense_sto(path).values()))


def _head(path, n_lines):
    lines = path.read_bytes().split(b"\n")
    return b"\n".join(lines[:n_lines]) + b"\n"


def _dot_bytes():
    from test_io_movella_dot import COLUMNS, HEADER, dot_rows

    return (HEADER + COLUMNS + "\n" + "".join(r + "\n" for r in dot_rows(n=80))).encode()


@pytest.fixture(scope="module")
def cases(shared_data, tmp_path_factory):
    imu = shared_data / "imu"
    out = {
        "xsens_raw": Case("xsens_raw", _head(imu / "walking_xsens_upperLeg.txt", 5 + 120), read_xsens_txt, ".txt",
                          "\t", 6, tuple(range(10))),
        "xsens_quat": Case("xsens_quat", _head(imu / "data_xsens.txt", 5 + 120), read_xsens_txt, ".txt", "\t", 6,
                           tuple(range(14))),
        "dot": Case("dot", _dot_bytes(), read_movella_dot_csv, ".csv", ",", 10, tuple(range(2)) + tuple(range(5, 18))),
        "c3d": Case("c3d", (imu / "LeftFoot-marche01.c3d").read_bytes(), read_c3d_imu, ".c3d", None, 0, ()),
    }
    rec = read_xsens_txt(imu / "walking_xsens_lowerLeg.txt").select(slice(0, 100))
    p = tmp_path_factory.mktemp("sto") / "src.sto"
    write_opensense_sto(p, rec.t, {"tibia_r_imu": fuse_orientations(rec)}, data_rate_hz=rec.rate_hz)
    out["sto"] = Case("sto", p.read_bytes(), _read_sto, ".sto", "\t", 7, (0, 1))
    folder = tmp_path_factory.mktemp("corrupt")
    for case in out.values():
        src = folder / f"{case.name}_original{case.suffix}"
        src.write_bytes(case.data)
        case.original = case.reader(src)
        case.path = folder / f"{case.name}_corrupted{case.suffix}"
    return out


def _differing_rows(a, b) -> set[int]:
    """Rows where any data field differs; the field sets must match."""
    rows: set[int] = set()
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None), f"field {f} appeared or vanished"
        if x is not None:
            # not bit-exact: renormalising a quaternion may round differently with the array's alignment
            rows |= set(np.flatnonzero(np.any(~np.isclose(x, y, rtol=1e-12, atol=1e-15), axis=1)).tolist())
    return rows


def _check(case: Case, data: bytes, *, must_raise_line: int | None = None, max_rows_changed: int = 0,
           removed_row: int | None = None):
    case.path.write_bytes(data)
    try:
        rec = case.reader(case.path)
    except ValueError as exc:
        msg = str(exc)
        assert str(case.path) in msg, msg
        if must_raise_line is not None:
            assert f"line {must_raise_line}" in msg, msg
        return None
    assert must_raise_line is None, f"corruption of line {must_raise_line} was not reported"
    orig = case.original
    if removed_row is not None and rec.n_samples == orig.n_samples - 1:
        orig = orig.select(np.delete(np.arange(orig.n_samples), removed_row))
    if rec.n_samples < orig.n_samples:  # a clean cut at a line end: a prefix of the data
        orig = orig.select(slice(0, rec.n_samples))
    assert rec.n_samples == orig.n_samples
    changed = _differing_rows(orig, rec)
    assert len(changed) <= max_rows_changed, f"{len(changed)} rows changed: {sorted(changed)[:10]}"
    return rec


NAMES = ["xsens_raw", "xsens_quat", "dot", "sto", "c3d"]


@pytest.mark.parametrize("name", NAMES)
@given(data=st.data())
def test_random_byte_flips(cases, name, data):
    case = cases[name]
    b = bytearray(case.data)
    n = data.draw(st.integers(1, 4), label="n_flips")
    lo = 0
    if name == "c3d":
        data_start = 512 * (int.from_bytes(case.data[16:18], "little") - 1)
        lo = 0 if data.draw(st.booleans(), label="anywhere") else data_start
    at = [data.draw(st.integers(lo, len(b) - 1), label="at") for _ in range(n)]
    for i in at:
        b[i] = data.draw(st.integers(0, 255), label="byte")
    if name == "c3d" and min(at) < data_start:
        # header/parameter flips: any outcome but a valid recording or ValueError is a failure;
        # a flipped GEN_SCALE or RATE is not detectable, so values are not compared
        case.path.write_bytes(bytes(b))
        try:
            rec = case.reader(case.path)
        except ValueError as exc:
            assert str(case.path) in str(exc)
            return
        assert rec.acc.shape == case.original.acc.shape and np.all(np.isfinite(rec.acc))
        return
    _check(case, bytes(b), max_rows_changed=n)


@pytest.mark.parametrize("name", NAMES)
@given(data=st.data())
def test_truncated_files(cases, name, data):
    case = cases[name]
    cut = data.draw(st.integers(0, len(case.data) - 1), label="cut")
    _check(case, case.data[:cut])


@pytest.mark.parametrize("name", NAMES)
def test_empty_and_blank_files(cases, name):
    case = cases[name]
    for blob in (b"", b"\n", b"  \r\n\t\n"):
        case.path.write_bytes(blob)
        with pytest.raises(ValueError, match=r"empty file|too short") as info:
            case.reader(case.path)
        assert str(case.path) in str(info.value)


def _data_lines(case: Case) -> list[bytes]:
    return case.data.split(b"\n")


TEXT = ["xsens_raw", "xsens_quat", "dot", "sto"]


def _fields(case: Case, line: bytes) -> list[bytes]:
    return line.split(case.delimiter.encode())


def _pick_line(case: Case, data) -> tuple[int, list[bytes]]:
    lines = _data_lines(case)
    last = len(lines) - 1  # the final element after the trailing newline is empty
    k = data.draw(st.integers(case.first_data_line - 1, last - 1), label="line index")
    return k, lines


@pytest.mark.parametrize("name", TEXT)
@given(data=st.data())
def test_non_numeric_field_names_the_line(cases, name, data):
    case = cases[name]
    k, lines = _pick_line(case, data)
    fields = _fields(case, lines[k])
    col = data.draw(st.sampled_from(case.used), label="column")
    junk = data.draw(st.sampled_from(JUNK), label="junk").encode()
    if name == "sto" and col > 0:  # a quaternion field "w,x,y,z": spoil one component
        parts = fields[col].split(b",")
        parts[data.draw(st.integers(0, 3), label="component")] = junk.replace(b",", b";")
        fields[col] = b",".join(parts)
    else:
        fields[col] = junk
    lines[k] = case.delimiter.encode().join(fields)
    _check(case, b"\n".join(lines), must_raise_line=k + 1)


@pytest.mark.parametrize("name", TEXT)
@given(data=st.data())
def test_wrong_field_count_names_the_line(cases, name, data):
    case = cases[name]
    k, lines = _pick_line(case, data)
    fields = _fields(case, lines[k])
    nonempty = [i for i, f in enumerate(fields) if f.strip(b" \r")]
    i = data.draw(st.sampled_from(nonempty), label="field")
    if data.draw(st.booleans(), label="drop"):
        del fields[i]
    else:
        fields.insert(i, fields[i])
    lines[k] = case.delimiter.encode().join(fields)
    _check(case, b"\n".join(lines), must_raise_line=k + 1)


@pytest.mark.parametrize("name", TEXT)
@given(data=st.data())
def test_cut_or_deleted_lines(cases, name, data):
    case = cases[name]
    k, lines = _pick_line(case, data)
    row = k - (case.first_data_line - 1)
    if data.draw(st.booleans(), label="delete"):
        del lines[k]
        _check(case, b"\n".join(lines), removed_row=row)
    else:
        at = data.draw(st.integers(0, max(0, len(lines[k]) - 1)), label="cut at")
        lines[k] = lines[k][:at]
        if not lines[k].strip():
            return  # an emptied line is covered by the empty-line tests of each reader
        _check(case, b"\n".join(lines), max_rows_changed=1)
