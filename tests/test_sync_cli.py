"""``vimocap sync audio``: JSON output keyed by the paths as given, exit 2 on bad input."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import soundfile as sf

from vimocap.cli import sync as sync_cli
from vimocap.sync import simulate as sim


def _parser():
    p = argparse.ArgumentParser(prog="vimocap")
    sub = p.add_subparsers(dest="command")
    sync_cli.add_parser(sub)
    return p


def _files(tmp_path):
    rng = np.random.default_rng(0)
    src = rng.standard_normal(6 * 16000) * np.repeat(rng.uniform(0, 1, 121) > 0.4, 800)[: 6 * 16000]
    names = []
    for k, o in enumerate([0.0, 1.5]):
        y = sim.camera_track(src, 16000, rate=16000, duration=4.0, offset=o)
        f = tmp_path / f"cam{k}.wav"
        sf.write(f, 0.2 * y, 16000)
        names.append(str(f))
    return names


def test_cli_json(tmp_path, capsys):
    files = _files(tmp_path)
    args = _parser().parse_args(["sync", "audio", *files, "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == files[0]
    assert set(out["offsets"]) == set(files) and set(out["confidence"]) == set(files)
    assert out["offsets"][files[1]] == pytest.approx(1.5, abs=1e-4)
    assert "drift_ppm" in out


def test_cli_table(tmp_path, capsys):
    files = _files(tmp_path)
    args = _parser().parse_args(["sync", "audio", *files])
    assert args.func(args) == 0
    assert "1.500000" in capsys.readouterr().out


def test_cli_bad_input_exit_2(tmp_path, capsys):
    files = _files(tmp_path)
    args = _parser().parse_args(["sync", "audio", files[0], str(tmp_path / "missing.mp4")])
    with pytest.raises(ValueError, match=r"missing\.mp4: no such file"):
        args.func(args)
    from vimocap.cli import main as cli_main

    if sync_cli not in cli_main._COMMANDS:
        pytest.skip("sync not yet registered in vimocap.cli.main (the lead adds it)")
    assert cli_main.main(["sync", "audio", files[0], str(tmp_path / "missing.mp4")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_refuses_unrelated_recordings_and_says_why(tmp_path, capsys):
    """Two recordings of different speech-like sounds: no offset, exit 2 (it used to print one,
    wrong, with a confidence of 10 above the threshold of 8)."""
    from vimocap.cli.main import main

    files = []
    for k in range(2):
        rng = np.random.default_rng(10 + k)
        src = rng.standard_normal(6 * 16000) * np.repeat(rng.uniform(0, 1, 121) > 0.4, 800)[: 6 * 16000]
        files.append(str(tmp_path / f"other{k}.wav"))
        sf.write(files[-1], 0.2 * src, 16000)
    assert main(["sync", "audio", *files]) == 2
    err = capsys.readouterr().err
    assert "other1.wav: cannot be synchronised" in err and "decorrelated copies" in err and "unrelated sound" in err
    assert main(["sync", "audio", *_files(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "x chance" in out and "1.500000" in out
