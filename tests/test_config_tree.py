"""The configuration tree (vimocap.tracking.config, vimocap.stages.track.TrackConfig): one set of
defaults, a doc per field, the TOML table round trip, errors that name the dotted path, and the
tracking options every command shares."""

from __future__ import annotations

import argparse
import dataclasses
import tomllib

import numpy as np
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from _sessions import synced_synthetic_session

from vimocap.cli.tracking_options import OPTIONS, read_config_file, tracking_config, value_at
from vimocap.stages.track import TrackConfig, config_from_table
from vimocap.tracking.config import TrackerConfig, iter_fields


def test_every_field_of_the_tree_has_a_one_line_doc():
    missing = [path for path, f, _ in iter_fields(TrackConfig) if not f.metadata.get("doc")]
    assert not missing, f"fields without a doc: {missing}"
    multi = [path for path, f, _ in iter_fields(TrackConfig) if "\n" in f.metadata["doc"]]
    assert not multi
    paths = [p for p, _, _ in iter_fields(TrackConfig)]
    assert len(paths) == len(set(paths)) and "tracker.pose_prior.centres_deg" in paths


def test_the_table_round_trips_through_toml():
    cfg = config_from_table({"passes": 2, "tracker": {"mode": "video", "refine": {"particles": 10},
                                                      "pose_prior": {"centres_deg": {"l_shoulder": 12.5}}},
                             "inputs": {"edges": "none", "start": 0.5}})
    text = tomli_w.dumps(cfg.as_table())
    back = config_from_table(tomllib.loads(text))
    assert back == cfg and back.inputs.end is None and back.inputs.start == 0.5
    assert config_from_table(TrackConfig().as_table()) == TrackConfig()
    # None is "none" for the edges (TOML has no null), whichever spelling the caller used
    assert dataclasses.replace(cfg.inputs, edges=None).edges == "none"


#: leaves with a simple valid value to change to, for the property test below
_CHANGES = {
    "tracker.annealing.particles": st.integers(2, 400), "tracker.annealing.layers": st.integers(1, 12),
    "tracker.energy.chamfer": st.floats(0, 2), "tracker.motion.std_joint": st.floats(0.01, 1.0),
    "tracker.pose_prior.dofs": st.sampled_from(["twist", "twist_euler", "all"]),
    "tracker.twist_motion.std_deg": st.dictionaries(st.sampled_from(["chest", "neck", "l_shoulder"]),
                                                    st.floats(0.1, 20.0), max_size=3),
    "tracker.refine.particles": st.sampled_from([0, 2, 30]), "tracker.imu.offset_rate": st.floats(0, 1),
    "inputs.step": st.integers(1, 5), "inputs.imu_window": st.floats(0, 0.2),
    "first_pose.method": st.sampled_from(["auto", "search", "keypoints"]), "passes": st.sampled_from([1, 2]),
}


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(_CHANGES)), st.none(), min_size=1).flatmap(
    lambda keys: st.fixed_dictionaries({k: _CHANGES[k] for k in keys})))
def test_any_partial_table_sets_exactly_its_paths(changes):
    table: dict = {}
    for path, v in changes.items():
        *heads, last = path.split(".")
        t = table
        for h in heads:
            t = t.setdefault(h, {})
        t[last] = v
    cfg = config_from_table(table)
    default = TrackConfig()
    for path, _, _ in iter_fields(TrackConfig):
        want = changes[path] if path in changes else value_at(default, path)
        got = value_at(cfg, path)
        assert got == pytest.approx(want) if isinstance(want, float) else got == want, path
    assert config_from_table(tomllib.loads(tomli_w.dumps(cfg.as_table()))) == cfg


def test_a_bad_table_names_the_dotted_path():
    cases = [({"tracker": {"refine": {"particels": 3}}}, r"tracker\.refine\.particels: unknown setting"),
             ({"tracker": {"annealing": {"particles": 1}}}, r"tracker\.annealing\.particles: expected >= 2"),
             ({"tracker": {"pose_prior": {"std": 0}}}, r"tracker\.pose_prior\.std: expected a finite number > 0"),
             ({"tracker": {"imu": {"offset_rate": 2.0}}}, r"tracker\.imu\.offset_rate: expected a finite number in \[0, 1\]"),
             ({"inputs": {"masks": "magic"}}, r"inputs\.masks: expected"),
             ({"first_pose": {"restarts": 0}}, r"first_pose\.restarts: expected an integer >= 1"),
             ({"tracker": "video"}, r"tracker: expected a table"), ({"passes": 3}, r"passes: expected 1")]
    for table, msg in cases:
        with pytest.raises(ValueError, match=msg):
            config_from_table(table)


def _parser(command: str) -> argparse.ArgumentParser:
    from vimocap.cli import batch, calibrate, demo, track

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    {"track": track.add_parser, "batch": batch.add_parser, "demo": demo.add_parser,
     "calibrate": calibrate.add_parser}[command](sub)
    return ap


def _tracking_options(ap: argparse.ArgumentParser, command: str) -> dict:
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    if command == "calibrate":
        sub = next(a for a in sub._actions if isinstance(a, argparse._SubParsersAction)).choices["session"]
    group = next(g for g in sub._action_groups if g.title and g.title.startswith("tracking"))
    return {a.option_strings[0]: (a.dest, a.help, a.choices) for a in group._group_actions}


def test_track_and_batch_offer_the_same_tracking_options_with_the_trees_defaults():
    track = _tracking_options(_parser("track"), "track")
    batch = _tracking_options(_parser("batch"), "batch")
    track.pop("--mode")  # track runs one mode; batch runs --modes, several
    assert track == batch
    calibrate = _tracking_options(_parser("calibrate"), "calibrate")
    assert calibrate == batch
    default = TrackConfig()
    for flag, path, _ in OPTIONS:
        dest, help_text, _ = track[flag]
        assert dest == path
        shown = value_at(default, path)
        assert f"(default {'none' if shown is None else shown}; {path})" in help_text, flag
    # the demo shares them, showing its own base (every second frame)
    demo = _tracking_options(_parser("demo"), "demo")
    assert set(demo) == set(batch) and "(default 2; inputs.step)" in demo["--step"][1]


def test_options_precedence_file_then_flags_then_set(tmp_path):
    saved = tmp_path / "cfg.toml"
    saved.write_text(tomli_w.dumps(config_from_table(
        {"tracker": {"annealing": {"particles": 77}, "refine": {"particles": 5}}, "seed": 3}).as_table()))
    ap = _parser("track")
    argv = ["track", "S", "--out", "R", "--config", str(saved)]
    cfg = tracking_config(ap.parse_args(argv))
    assert (cfg.tracker.annealing.particles, cfg.tracker.refine.particles, cfg.seed) == (77, 5, 3)
    cfg = tracking_config(ap.parse_args([*argv, "--particles", "90", "--set", "tracker.refine.particles=0",
                                         "--set", "tracker.mode=video", "--set", "inputs.edges=none"]))
    assert (cfg.tracker.annealing.particles, cfg.tracker.refine.particles, cfg.seed) == (90, 0, 3)
    assert cfg.mode == "video" and cfg.inputs.edges == "none"
    # a flag not given keeps the file's value, not the flag's default
    assert tracking_config(ap.parse_args([*argv, "--step", "2"])).tracker.annealing.particles == 77
    with pytest.raises(ValueError, match=r"tracker\.annealing\.particels: unknown setting"):
        tracking_config(ap.parse_args([*argv, "--set", "tracker.annealing.particels=3"]))
    with pytest.raises(ValueError, match="expected PATH=VALUE"):
        tracking_config(ap.parse_args([*argv, "--set", "tracker.mode"]))
    with pytest.raises(ValueError, match="no such file"):
        read_config_file(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("particles = [")
    with pytest.raises(ValueError, match=r"bad\.toml: not a TOML file"):
        read_config_file(tmp_path / "bad.toml")


@pytest.fixture(scope="module")
def tiny_session(tmp_path_factory):
    from vimocap.synth import SynthConfig

    root = tmp_path_factory.mktemp("tree")
    return synced_synthetic_session(SynthConfig(body="capsules", duration=2.0, cameras=2, width=160, height=96, fps=25.0, seed=4),
                                    root / "session")


def test_a_results_recorded_configuration_repeats_it_bit_for_bit(tiny_session, tmp_path):
    from vimocap.cli.main import main
    from vimocap.results.format import load_result

    first = ["track", str(tiny_session), "--out", str(tmp_path / "a"), "--mode", "video", "--particles", "30",
             "--layers", "2", "--refine-particles", "8", "--refine-layers", "1", "--width", "64", "--step", "5",
             "--init-refine", "1", "--init-restarts", "1", "--seed", "11", "--set", "tracker.pose_prior.weight=0.1",
             "--no-progress"]
    assert main(first) == 0
    a = load_result(tmp_path / "a")
    assert a.config["tracker"]["pose_prior"]["weight"] == 0.1 and a.config["seed"] == 11
    assert main(["track", str(tiny_session), "--out", str(tmp_path / "b"), "--config", str(tmp_path / "a"),
                 "--no-progress"]) == 0
    b = load_result(tmp_path / "b")
    assert dict(b.config) == dict(a.config)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.arrays["energies"], b.arrays["energies"])
    # and another seed is another run (the test can fail)
    assert main(["track", str(tiny_session), "--out", str(tmp_path / "c"), "--config", str(tmp_path / "a"),
                 "--seed", "12", "--no-progress"]) == 0
    assert not np.array_equal(load_result(tmp_path / "c").poses, a.poses)


def test_the_tracker_reads_the_trees_units():
    # the tree holds degrees where a field says _deg; the tracker converts once
    from vimocap.body import default_humanoid
    from vimocap.tracking.tracker import Tracker

    model = default_humanoid()
    cfg = dataclasses.replace(TrackerConfig(mode="video"), pose_prior=dataclasses.replace(
        TrackerConfig().pose_prior, centres_deg={"r_shoulder": -30.0}))
    trk = Tracker(model, [], cfg)
    centres = {tj.name: c for tj, c in trk.term("pose_prior").twists}
    assert centres["r_shoulder"] == pytest.approx(np.deg2rad(-30.0)) and centres["l_shoulder"] == 0.0
