"""Session folders: round trip, validation errors that name the file and field, atomic updates."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vimocap.geometry import rot_z
from vimocap.sensors import default_placement
from vimocap.body import default_humanoid
from vimocap.session import (
    SESSION_FILE,
    CalibrationResults,
    CameraEntry,
    GroundTruthFiles,
    ImuEntry,
    ImuFiles,
    Rates,
    Session,
    Subject,
    SyncResults,
    load_cameras,
    load_session,
    save_session,
    session_from_dict,
    update_calibration,
    update_section,
    update_sync,
)
from vimocap.vision import Camera, intrinsic_matrix, save_calibration

REPO = Path(__file__).resolve().parents[1]


def _make_folder(root: Path) -> Session:
    """A small but complete session folder (dummy data files: only their existence is checked)."""
    (root / "videos").mkdir(parents=True)
    (root / "imu").mkdir()
    (root / "calibration").mkdir()
    (root / "masks" / "cam0").mkdir(parents=True)
    K = intrinsic_matrix(800.0, 800.0, 479.5, 269.5)
    cams = [Camera.look_at(f"cam{k}", 960, 540, K, [4.0 * np.cos(k), 4.0 * np.sin(k), 1.5], [0, 0, 1], fps=50.0)
            for k in range(2)]
    save_calibration(root / "calibration" / "cameras.toml", cams)
    for c in cams:
        (root / "videos" / f"{c.name}.mp4").write_bytes(b"\x00")
    placements = default_placement(default_humanoid())[:3]
    for p in placements:
        (root / "imu" / f"{p.name}.txt").write_text("// dummy\n")
    session = Session(
        name="test",
        cameras=tuple(CameraEntry(c.name, f"videos/{c.name}.mp4", "calibration/cameras.toml", 50.0,
                                  masks="masks/cam0" if c.name == "cam0" else None) for c in cams),
        imus=tuple(ImuEntry(p.name, p.segment, f"imu/{p.name}.txt", p.role, "xsens_txt", p.R_BS, p.position_B)
                   for p in placements),
        rates=Rates(imu_hz=100.0, camera_fps=50.0, audio_hz=48000.0),
        subject=Subject(height=1.7),
        metadata={"note": "unit test", "numbers": [1, 2]},
    )
    save_session(session, root)
    return session


@pytest.fixture()
def folder(tmp_path) -> Path:
    _make_folder(tmp_path / "s")
    return tmp_path / "s"


def _edit(folder: Path, old: str, new: str, count: int = 1) -> None:
    p = folder / SESSION_FILE
    text = p.read_text()
    assert old in text, old
    p.write_text(text.replace(old, new, count))


def test_round_trip_is_exact(folder):
    s = load_session(folder)
    again = load_session(folder / SESSION_FILE)  # the file itself is accepted too
    assert s == again
    assert s.folder == folder
    assert s.camera_names == ("cam0", "cam1")
    assert s.imu_names == ("pelvis", "r_shank", "l_shank")
    ref = default_placement(default_humanoid())[0]
    assert np.array_equal(s.imu("pelvis").R_BS, ref.R_BS)  # floats written exactly
    assert s.imu("pelvis").placement() == ref
    assert s.metadata == {"note": "unit test", "numbers": [1, 2]}
    assert s.path("videos/cam0.mp4") == folder / "videos" / "cam0.mp4"
    assert [c.name for c in load_cameras(s)] == ["cam0", "cam1"]
    assert s.camera_offset("cam1") is None
    assert [e.name for e in s.imus_with_role("tracking")] == ["pelvis", "r_shank", "l_shank"]


def test_written_toml_is_readable(folder):
    text = (folder / SESSION_FILE).read_text()
    doc = tomllib.loads(text)
    assert doc["format"] == "vimocap.session" and doc["version"] == 1
    # matrices on one line each
    assert re.search(r"^R_BS = \[\[.*\]\]$", text, re.M)


@pytest.mark.parametrize("old,new,needle", [
    ('video = "videos/cam1.mp4"', 'video = "videos/missing.mp4"', "cameras[1] ('cam1'): field 'video': file 'videos/missing.mp4' not found"),
    ('data = "imu/r_shank.txt"', 'data = "imu/gone.txt"', "imus[1] ('r_shank'): field 'data': file 'imu/gone.txt' not found"),
    ('masks = "masks/cam0"', 'masks = "masks/nothere"', "field 'masks': folder 'masks/nothere' not found"),
    ('\nfps = 50.0', '\nfps = "fast"', "field 'fps': expected a positive number, got 'fast'"),
    ('\nfps = 50.0', '\nfps = -5.0', "field 'fps': expected a positive finite number"),
    ('role = "tracking"', 'role = "spare"', "field 'role': expected one of"),
    ('format = "xsens_txt"', 'format = "csv"', "field 'format': expected one of"),
    ('video = "videos/cam0.mp4"', 'vidoe = "videos/cam0.mp4"', "unknown field(s) ['vidoe']"),
    ('name = "cam1"', 'name = "cam0"', "cameras: expected unique names, got duplicates ['cam0']"),
    ('version = 1', 'version = 7', "field 'version': expected an integer in [1, 1], got 7"),
    ('format = "vimocap.session"', 'format = "other"', "field 'format': expected 'vimocap.session'"),
    ('imu_hz = 100.0', 'imu_hz = 0.0', "[rates]: rates.imu_hz: expected a positive finite number"),
    ('height = 1.7', 'height = 17.0', "subject.height: expected a body height"),
    ('name = "test"', 'name = "test"\nbogus = 1', "unknown field(s) ['bogus']"),
    ('segment = "r_shank"', 'segment = "r_shin"', "imus[1] ('r_shank'): field 'segment': 'r_shin' is not a segment of "
                                                   "the default humanoid"),
])
def test_errors_name_file_and_field(folder, old, new, needle):
    _edit(folder, old, new)
    with pytest.raises(ValueError) as info:
        load_session(folder)
    msg = str(info.value)
    assert str(folder / SESSION_FILE) in msg
    assert needle in msg, msg


def test_bad_rotation_is_named(folder):
    text = (folder / SESSION_FILE).read_text()
    m = re.search(r"^R_BS = (.*)$", text, re.M)
    _edit(folder, m.group(0), "R_BS = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]")
    with pytest.raises(ValueError, match=r"imus\[0\] \('pelvis'\): imu 'pelvis': field 'R_BS': expected a rotation"):
        load_session(folder)


def test_not_toml_and_missing_folder(tmp_path, folder):
    (folder / SESSION_FILE).write_text("format = [unclosed\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_session(folder)
    with pytest.raises(ValueError, match=r"session folder .* not found"):
        load_session(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="session file not found"):
        load_session(empty)


def test_camera_missing_from_calibration(folder):
    K = intrinsic_matrix(800.0, 800.0, 479.5, 269.5)
    save_calibration(folder / "calibration" / "cameras.toml",
                     [Camera.look_at("cam0", 960, 540, K, [4.0, 0.0, 1.5], [0, 0, 1])])
    with pytest.raises(ValueError, match=r"cameras\[1\] \('cam1'\): field 'calibration': 'calibration/cameras.toml' "
                                         r"has no camera named 'cam1'"):
        load_session(folder)
    assert load_session(folder, check_calibration=False).camera_names == ("cam0", "cam1")


def test_update_sync_and_calibration(folder):
    before = load_session(folder)
    s = update_sync(folder, SyncResults("cam0", {"cam0": 0.0, "cam1": -0.25}, imu_offset=1.5, method="test",
                                        details={"rms_ms": 0.3}))
    assert s.camera_offset("cam1") == -0.25 and s.sync.imu_offset == 1.5
    R_WI = rot_z(0.6)
    R = rot_z(0.1) @ before.imu("r_shank").R_BS
    s = update_calibration(folder, CalibrationResults(R_WI=R_WI, R_BS={"r_shank": R}, method="m"))
    loaded = load_session(folder)
    assert loaded == s
    assert loaded.sync.details == {"rms_ms": 0.3}
    assert np.array_equal(loaded.calibration.R_WI, R_WI)
    assert np.allclose(loaded.R_BS("r_shank"), R) and np.array_equal(loaded.R_BS("pelvis"), before.R_BS("pelvis"))
    # everything else is kept
    assert dataclasses.replace(loaded, sync=None, calibration=None) == before
    # removing a section
    assert update_section(folder, "sync", None).sync is None


def test_invalid_update_leaves_the_file_alone(folder):
    original = (folder / SESSION_FILE).read_bytes()
    with pytest.raises(ValueError, match=r"sync.camera_offsets: unknown cameras \['cam9'\]"):
        update_section(folder, "sync", {"reference": "cam0", "camera_offsets": {"cam0": 0.0, "cam1": 0.1, "cam9": 1.0}})
    with pytest.raises(ValueError, match="no offset for cameras"):
        update_sync(folder, SyncResults("cam0", {"cam0": 0.0}))
    with pytest.raises(ValueError, match=r"calibration\.R_BS: unknown sensors"):
        update_calibration(folder, CalibrationResults(R_BS={"nose": np.eye(3)}))
    with pytest.raises(ValueError, match="section: expected one of"):
        update_section(folder, "cameras", {})
    assert (folder / SESSION_FILE).read_bytes() == original
    assert sorted(p.name for p in folder.iterdir()) == ["calibration", "imu", "masks", "session.toml", "videos"]


def test_dataclass_validation():
    with pytest.raises(ValueError, match=r"camera\.name: expected a non-empty name"):
        CameraEntry("", "v.mp4", "c.toml", 30.0)
    with pytest.raises(ValueError, match="use '/' as the path separator"):
        CameraEntry("c", "videos\\c.mp4", "c.toml", 30.0)
    with pytest.raises(ValueError, match="no nominal placement: R_BS, position_B unknown"):
        ImuEntry("s", "pelvis", "s.txt").placement()
    with pytest.raises(ValueError, match="cameras: expected at least one camera entry"):
        Session("x", ())
    with pytest.raises(ValueError, match=r"sync\.camera_offsets: expected an offset for the reference camera"):
        SyncResults("cam0", {"cam1": 0.0})
    with pytest.raises(ValueError, match=r"calibration\.R_WI: expected a rotation"):
        CalibrationResults(R_WI=np.ones((3, 3)))
    g = GroundTruthFiles("a.toml", "b.npz")
    assert (g.summary, g.arrays) == ("a.toml", "b.npz")
    assert ImuFiles().orientations is None


def test_save_needs_a_folder(tmp_path):
    s = Session("x", (CameraEntry("c", "v.mp4", "c.toml", 30.0),))
    with pytest.raises(ValueError, match="the session has no folder"):
        save_session(s)
    with pytest.raises(ValueError, match="does not exist"):
        save_session(s, tmp_path / "missing")
    path = save_session(s, tmp_path)
    assert path == tmp_path / SESSION_FILE
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_docs_example_parses():
    text = (REPO / "docs" / "session-format.md").read_text()
    block = re.search(r"### Example\n\n```toml\n(.*?)```", text, re.S).group(1)
    s = session_from_dict(tomllib.loads(block), "docs example")
    assert s.camera_names == ("cam0", "cam1")
    assert s.sync.camera_offsets["cam1"] == -0.106
    assert s.calibration.R_WI.shape == (3, 3)
