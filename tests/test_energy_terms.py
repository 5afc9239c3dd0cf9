"""The tracker's energy as parts (vimocap.tracking.energy_terms): the built-in terms sum to the
tracker's energy, and a new term is one registered class and one configuration entry, as the
example in docs/design.md §6.3 shows (this test runs that example)."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from vimocap.body import default_humanoid
from vimocap.body.fk import forward_kinematics
from vimocap.stages.track import config_from_table
from vimocap.tracking.config import TrackerConfig
from vimocap.tracking.energy_terms import (BUILTIN_TERMS, EnergyTerm, register_term, registered_terms,
                                           unregister_term)
from vimocap.tracking.tracker import Tracker
from vimocap.tracking.start import on_floor
from vimocap.vision.camera import Camera
from vimocap.vision.energy import FrameObservation
from vimocap.vision.render import project_capsules, render_silhouettes

DESIGN = Path(__file__).resolve().parents[1] / "docs" / "design.md"
MODEL = default_humanoid()


def _example_source() -> str:
    text = DESIGN.read_text(encoding="utf-8")
    section = text.split("### 6.3", 1)[1].split("### 6.4", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "docs/design.md §6.3: expected one python block (the new-term example)"
    return blocks[0]


@pytest.fixture
def floor_term():
    namespace: dict = {}
    exec(compile(_example_source(), "docs/design.md §6.3", "exec"), namespace)  # noqa: S102 (our own doc)
    yield namespace["FloorTerm"]
    unregister_term("floor")


def _cameras():
    K = np.array([[90.0, 0.0, 60.0], [0.0, 90.0, 45.0], [0.0, 0.0, 1.0]])
    return [Camera.look_at(f"c{k}", 120, 90, K, [3.5 * np.cos(a), 3.5 * np.sin(a), 1.2], [0.0, 0.0, 0.9])
            for k, a in enumerate(2 * np.pi * np.arange(3) / 3)]


def _standing():
    return on_floor(MODEL, MODEL.zero_pose())


def _sunk_pose():
    x = _standing()
    x[2] -= 0.05  # the whole body 5 cm down: the feet under the floor
    return x


def test_the_documented_term_is_one_class_and_one_configuration_entry(floor_term):
    assert registered_terms()["floor"] is floor_term and issubclass(floor_term, EnergyTerm)
    cams = _cameras()
    x = _sunk_pose()
    obs = FrameObservation(render_silhouettes(project_capsules(MODEL, cams, _standing()[None]))[0])
    plain = Tracker(MODEL, cams, TrackerConfig(mode="video"))
    cfg = config_from_table({"tracker": {"mode": "video", "terms": {"floor": {"weight": 0.5}}}}).tracker
    with_floor = Tracker(MODEL, cams, cfg)
    assert [t.name for t in with_floor.terms] == [t.name for t in plain.terms] + ["floor"]
    # the NumPy reference of the example's energy: mean over the feet of (depth / 2 cm)^2
    _, p = forward_kinematics(MODEL, x[None])
    feet = [MODEL.segment_index(s) for s in ("l_foot", "r_foot")]
    ref = np.mean((np.maximum(-p[0, feet, 2], 0.0) / 0.02) ** 2)
    assert ref > 0
    assert with_floor.term_energy("floor", x)[0] == pytest.approx(ref, rel=1e-12)
    gap = with_floor.energy(obs, x[None])[0] - plain.energy(obs, x[None])[0]
    assert gap == pytest.approx(0.5 * ref, rel=1e-9)
    # the rest pose stands on the floor: no energy
    assert with_floor.term_energy("floor", _standing())[0] == 0.0
    # the entry travels through TOML with the rest of the tree
    tree = config_from_table({"tracker": {"terms": {"floor": {"weight": 0.5, "tolerance_m": 0.03}}}})
    back = config_from_table(tomllib.loads(tomli_w.dumps(tree.as_table())))
    assert back == tree and back.tracker.terms == {"floor": {"weight": 0.5, "tolerance_m": 0.03}}


def test_a_bad_term_entry_names_the_term(floor_term):
    with pytest.raises(ValueError, match=r"terms\.flor: unknown energy term \(registered: floor\)"):
        TrackerConfig(terms={"flor": {"weight": 1.0}})
    with pytest.raises(ValueError, match=r"tracker\.terms\.floor\.tolerance: unknown setting"):
        config_from_table({"tracker": {"terms": {"floor": {"tolerance": 1.0}}}})
    with pytest.raises(ValueError, match="terms: expected"):
        TrackerConfig(terms=[("floor", {})])


def test_register_term_refuses_what_is_not_a_term():
    with pytest.raises(ValueError, match="EnergyTerm subclass"):
        register_term(dict)

    class Image(EnergyTerm):
        name = "image"

        @dataclasses.dataclass(frozen=True)
        class Config:
            weight: float = 0.0

    with pytest.raises(ValueError, match="'image' is taken"):
        register_term(Image)

    class NoWeight(EnergyTerm):
        name = "no_weight"

        @dataclasses.dataclass(frozen=True)
        class Config:
            scale: float = 1.0

    with pytest.raises(ValueError, match="a 'weight' field"):
        register_term(NoWeight)
    assert "no_weight" not in registered_terms()


@pytest.mark.parametrize("mode", ["video", "hybrid"])
def test_the_energy_is_the_weighted_sum_of_its_terms_in_order(mode):
    # each term alone (term_energy) times its weight, summed in order, is the tracker's energy bit
    # for bit; and the motion-prior terms leave the sum inside without_motion_prior
    from vimocap.manifold.split import split_for_sensors

    cams = _cameras()
    rng = np.random.default_rng(3)
    truth = _standing()
    obs = FrameObservation(render_silhouettes(project_capsules(MODEL, cams, truth[None]))[0])
    sensors = [(n, s, np.eye(3)) for n, s in (("pelvis", "pelvis"), ("l_shank", "l_shank"), ("r_shank", "r_shank"))]
    split = split_for_sensors(MODEL, sensors) if mode == "hybrid" else None
    cfg = config_from_table({"tracker": {"mode": mode, "motion": {"weight": 0.3},
                                         "pose_prior": {"weight": 0.2}, "twist_motion": {"weight": 0.4}}}).tracker
    trk = Tracker(MODEL, cams, cfg, split=split)
    assert [type(t) for t in trk.terms] == list(BUILTIN_TERMS)
    poses = truth + rng.normal(scale=0.1, size=(6, MODEL.n_dofs))
    trk.set_reference(truth + 0.05)
    total = trk.energy(obs, poses)
    parts = [t.weight * trk.term_energy(t.name, poses, obs) for t in trk.terms
             if t.name != "keypoints"]  # no keypoints in this observation: the term does not apply
    expected = parts[0]
    for part in parts[1:]:
        expected = expected + part
    np.testing.assert_array_equal(total, expected)
    assert all(np.all(part > 0) for part in parts)
    with trk.without_motion_prior():
        still = trk.energy(obs, poses)
    np.testing.assert_array_equal(still, parts[0] + parts[1])
