"""benchmarks/tracking.py --resume: a session of another person than the options render is refused
(the subject's shape space leaves out --person: a mismatch would leave the rendered body's own
shape in it)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import tracking as bench  # noqa: E402


def _session(tmp_path, person, garment):
    gt = tmp_path / "ground_truth"
    gt.mkdir(parents=True)
    (gt / "truth.toml").write_text(f'[body]\nkind = "human"\nperson = {person}\nname = "x"\ngarment = "{garment}"\n'
                                   '[config]\nseed = 3\n', encoding="utf-8")
    return tmp_path


def test_a_resumed_session_of_another_person_is_refused(tmp_path):
    sdir = _session(tmp_path, 4, "skirt")
    with pytest.raises(ValueError, match=r"truth\.toml \[body\] renders kind 'human', person 4, garment 'skirt'"):
        bench._check_resumed_body(sdir, argparse.Namespace(person=1, garment="none", session_seed=3))
    with pytest.raises(ValueError, match="garment"):
        bench._check_resumed_body(sdir, argparse.Namespace(person=4, garment="none", session_seed=3))
    bench._check_resumed_body(sdir, argparse.Namespace(person=4, garment="skirt", session_seed=3))  # its own: fine
    with pytest.raises(ValueError, match=r"\[config\] seed is 3, but the options ask for --session-seed 0"):
        bench._check_resumed_body(sdir, argparse.Namespace(person=4, garment="skirt", session_seed=0))


def test_the_second_pass_leaves_the_session_naming_no_model(tmp_path):
    """--subject-refit names the refit model in session.toml for its pass only: the file is as it
    was afterwards, also when the pass fails (a resumed session must name no body model, or its
    truth-input check would take the refit for the ground truth)."""
    toml = tmp_path / "session.toml"
    text = '[subject]\nheight = 1.66\n'
    toml.write_text(text, encoding="utf-8")
    with bench._session_text_kept(tmp_path):
        toml.write_text(text + 'model = "subject/refitted.toml"\n', encoding="utf-8")
    assert toml.read_text(encoding="utf-8") == text
    with pytest.raises(RuntimeError, match="the pass failed"), bench._session_text_kept(tmp_path):
        toml.write_text(text + 'model = "subject/refitted.toml"\n', encoding="utf-8")
        raise RuntimeError("the pass failed")
    assert toml.read_text(encoding="utf-8") == text
    assert not (tmp_path / "session.toml.tmp").exists()
