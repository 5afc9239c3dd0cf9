"""IMU placement: the default ten sensors, validation of ImuPlacement, specs, and TOML dicts."""

from __future__ import annotations

import itertools
import math
import tomllib

import numpy as np
import pytest
import tomli_w

from vimocap.body import default_humanoid, scale_model
from vimocap.geometry import geodesic_angle
from vimocap.sensors import (
    DEFAULT_SENSOR_SPECS,
    ImuPlacement,
    PlacementConfig,
    SensorSpec,
    check_placements,
    default_placement,
    place_sensor,
    place_sensors,
    placements_from_dict,
    placements_to_dict,
    surface_distance,
)

HUMAN = default_humanoid()
PLACED = default_placement(HUMAN)
TRACKING = ("pelvis", "r_shank", "l_shank", "r_forearm", "l_forearm")
VALIDATION = ("chest", "r_upper_arm", "l_upper_arm", "r_thigh", "l_thigh")


def _signed_permutations() -> np.ndarray:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[range(3), perm] = signs
            if np.linalg.det(M) > 0:
                out.append(M)
    return np.array(out)


def _capsule_normal(capsule, point: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance of ``point`` from the capsule surface and the outward normal there (by hand)."""
    ax = capsule.p1 - capsule.p0
    L2 = float(ax @ ax)
    u = 0.0 if L2 == 0 else float(np.clip((point - capsule.p0) @ ax / L2, 0.0, 1.0))
    r = point - (capsule.p0 + u * ax)
    return float(np.linalg.norm(r)) - capsule.radius, r / np.linalg.norm(r)


# ----------------------------------------------------------------------------- default placement
def test_default_placement_is_the_papers_ten_sensors():
    assert len(PLACED) == 10
    assert tuple(p.name for p in PLACED if p.role == "tracking") == TRACKING
    assert tuple(p.name for p in PLACED if p.role == "validation") == VALIDATION
    assert all(p.segment == p.name for p in PLACED)  # one sensor per segment, named after it
    assert all(p.segment in HUMAN.segment_names for p in PLACED)


def test_default_positions_lie_on_the_skin_and_z_points_out():
    for p in PLACED:
        caps = HUMAN.segments[HUMAN.segment_index(p.segment)].capsules
        dist, normal = min((_capsule_normal(c, p.position_B) for c in caps), key=lambda d: abs(d[0]))
        assert abs(dist) < 1e-12, p.name
        assert abs(surface_distance(HUMAN, p)) < 1e-12
        # z_S is the outward skin normal up to the strap misalignment (a few degrees)
        tilt = math.degrees(math.acos(np.clip(p.R_BS[:, 2] @ normal, -1, 1)))
        assert tilt < 8.0, (p.name, tilt)


def test_default_positions_are_anatomical():
    pos = {p.name: p.position_B for p in PLACED}
    assert pos["pelvis"][0] < 0  # on the back (model faces +x)
    assert pos["chest"][0] > 0  # on the sternum
    for side, sign in (("r", -1.0), ("l", 1.0)):  # right side is y < 0: lateral straps
        for seg in ("thigh", "shank", "upper_arm", "forearm"):
            assert sign * pos[f"{side}_{seg}"][1] > 0.03, (side, seg)
        # the forearm sensor sits near the wrist: within 10 cm of the hand site, far from the elbow
        hand = HUMAN.sites[HUMAN.site_index(f"{side}_hand")].position
        assert np.linalg.norm(pos[f"{side}_forearm"] - hand) < 0.1
        assert np.linalg.norm(pos[f"{side}_forearm"]) > 0.15
    # left and right are mirror images in position (y -> -y)
    for seg in ("thigh", "shank", "upper_arm", "forearm"):
        np.testing.assert_allclose(pos[f"l_{seg}"], pos[f"r_{seg}"] * [1, -1, 1], atol=1e-6)  # URDF rounding


def test_default_mountings_are_not_aligned_with_the_segment():
    perms = _signed_permutations()
    assert len(perms) == 24
    for p in PLACED:
        gap = math.degrees(float(geodesic_angle(perms, p.R_BS).min()))
        assert gap > 1.0, (p.name, gap)  # never the identity or an axis swap by accident
    # and no two sensors share a mounting
    for a, b in itertools.combinations(PLACED, 2):
        assert math.degrees(float(geodesic_angle(a.R_BS, b.R_BS))) > 0.5, (a.name, b.name)


def test_default_placement_scales_with_the_model():
    big = default_placement(scale_model(HUMAN, 1.2))
    for a, b in zip(PLACED, big):
        np.testing.assert_allclose(b.position_B, 1.2 * a.position_B, atol=1e-14)
        np.testing.assert_allclose(b.R_BS, a.R_BS, atol=1e-15)


def test_mounting_jitter_is_seeded_and_sized():
    cfg = PlacementConfig(mounting_jitter_rad=math.radians(5.0))
    a = default_placement(HUMAN, cfg, rng=3)
    b = default_placement(HUMAN, cfg, rng=3)
    c = default_placement(HUMAN, cfg, rng=4)
    assert a == b
    assert a != c
    ang = np.degrees([float(geodesic_angle(p.R_BS, q.R_BS)) for p, q in zip(PLACED, a)])
    assert np.all(ang > 0.1) and np.all(ang < 20.0)
    for p, q in zip(PLACED, a):  # jitter turns the sensor, it does not move it
        np.testing.assert_array_equal(p.position_B, q.position_B)
    # the RMS over many draws matches the configured angle
    specs = tuple(SensorSpec(f"s{i}", "r_shank", outward_B=(0, -1, 0)) for i in range(400))
    base = place_sensor(HUMAN, specs[0]).R_BS
    jit = place_sensors(HUMAN, specs, mounting_jitter_rad=math.radians(5.0), rng=1)
    rms = math.degrees(math.sqrt(np.mean([float(geodesic_angle(base, p.R_BS)) ** 2 for p in jit])))
    assert abs(rms - 5.0) < 0.4


def test_custom_spec_construction_by_hand():
    # lateral right thigh, halfway down its capsule, x_S pointing down, no extra mounting
    spec = SensorSpec("thigh", "r_thigh", "tracking", outward_B=(0.0, -1.0, 0.3), x_hint_B=(0.0, 0.0, -1.0), along=0.5)
    p = place_sensor(HUMAN, spec)
    cap = HUMAN.segments[HUMAN.segment_index("r_thigh")].capsules[0]  # (0,0,-0.06) -> (0,0,-0.36), r 0.055
    np.testing.assert_allclose(p.position_B, [0.0, -cap.radius, 0.5 * (cap.p0[2] + cap.p1[2])], atol=1e-15)
    # z_S = -y_B (out of the skin), x_S = -z_B (down), y_S = z_S x x_S = (-y) x (-z) = +x_B
    np.testing.assert_allclose(p.R_BS, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-6)  # capsule axis ~z
    turned = place_sensor(HUMAN, SensorSpec("t", "r_thigh", outward_B=(0, -1, 0), x_hint_B=(0, 0, -1),
                                            mounting_rad=(0.0, 0.0, math.radians(10.0))))
    assert math.isclose(math.degrees(float(geodesic_angle(p.R_BS, turned.R_BS))), 10.0, rel_tol=1e-12)
    np.testing.assert_allclose(turned.R_BS[:, 2], p.R_BS[:, 2], atol=1e-15)  # a turn about z_S keeps z_S


def test_custom_list_is_accepted_everywhere():
    mine = (ImuPlacement("a", "head", np.eye(3), [0.0, 0.1, 0.2], "validation"),)
    assert check_placements(HUMAN, mine) == mine
    assert check_placements(HUMAN, mine[0]) == mine


# ----------------------------------------------------------------------------- validation
def test_imu_placement_validates_and_projects():
    R = np.eye(3) + 1e-8 * np.array([[0, 1, 0], [0, 0, 0], [0, 0, 0]])
    p = ImuPlacement("a", "pelvis", R, [0, 0, 0])
    np.testing.assert_allclose(p.R_BS.T @ p.R_BS, np.eye(3), atol=1e-15)
    assert float(geodesic_angle(p.R_BS, np.eye(3))) < 1e-7
    with pytest.raises(ValueError, match="R_BS"):
        ImuPlacement("a", "pelvis", np.eye(3) * 1.01, [0, 0, 0])
    with pytest.raises(ValueError, match="R_BS"):
        ImuPlacement("a", "pelvis", np.diag([1.0, 1.0, -1.0]), [0, 0, 0])  # a reflection
    with pytest.raises(ValueError, match=r"R_BS: expected shape \(3, 3\)"):
        ImuPlacement("a", "pelvis", np.eye(4), [0, 0, 0])
    with pytest.raises(ValueError, match="position_B"):
        ImuPlacement("a", "pelvis", np.eye(3), [0, 0])
    with pytest.raises(ValueError, match="position_B"):
        ImuPlacement("a", "pelvis", np.eye(3), [0, np.nan, 0])
    with pytest.raises(ValueError, match="role"):
        ImuPlacement("a", "pelvis", np.eye(3), [0, 0, 0], "both")
    with pytest.raises(ValueError, match="name"):
        ImuPlacement("", "pelvis", np.eye(3), [0, 0, 0])
    with pytest.raises(ValueError, match="segment"):
        ImuPlacement("a", "pel vis", np.eye(3), [0, 0, 0])


def test_imu_placement_is_read_only_and_hashable():
    p = PLACED[0]
    with pytest.raises(ValueError):
        p.R_BS[0, 0] = 2.0
    with pytest.raises(ValueError):
        p.position_B[0] = 2.0
    q = ImuPlacement(p.name, p.segment, p.R_BS.copy(), p.position_B.copy(), p.role)
    assert p == q and hash(p) == hash(q) and len({p, q}) == 1
    assert p != ImuPlacement(p.name, p.segment, p.R_BS, p.position_B + [0, 0, 1e-9], p.role)
    np.testing.assert_allclose(np.sum(p.q_BS_wxyz**2), 1.0, atol=1e-15)


def test_spec_and_config_validation():
    with pytest.raises(ValueError, match="along"):
        SensorSpec("a", "pelvis", along=1.5)
    with pytest.raises(ValueError, match="outward_B"):
        SensorSpec("a", "pelvis", outward_B=(0, 0, 0))
    with pytest.raises(ValueError, match="role"):
        SensorSpec("a", "pelvis", role="x")
    with pytest.raises(ValueError, match="capsule"):
        SensorSpec("a", "pelvis", capsule=-1)
    with pytest.raises(ValueError, match=r"outward_B.*along the capsule axis"):
        place_sensor(HUMAN, SensorSpec("a", "r_shank", outward_B=(0, 0, 1)))
    with pytest.raises(ValueError, match="x_hint_B"):
        place_sensor(HUMAN, SensorSpec("a", "r_shank", outward_B=(0, -1, 0), x_hint_B=(0, 1, 0)))
    with pytest.raises(ValueError, match="capsule"):
        place_sensor(HUMAN, SensorSpec("a", "r_shank", capsule=3))
    with pytest.raises(ValueError, match="unknown segment"):
        place_sensor(HUMAN, SensorSpec("a", "tail"))
    with pytest.raises(ValueError, match=r"expected unique names, .* is given twice"):
        PlacementConfig(sensors=(DEFAULT_SENSOR_SPECS[0], DEFAULT_SENSOR_SPECS[0]))
    with pytest.raises(ValueError, match="mounting_jitter_rad"):
        PlacementConfig(mounting_jitter_rad=-0.1)
    with pytest.raises(ValueError, match="config"):
        default_placement(HUMAN, {"sensors": ()})


def test_check_placements_errors():
    p = PLACED[0]
    with pytest.raises(ValueError, match=r"expected unique names, .* is given twice"):
        check_placements(HUMAN, [p, p])
    with pytest.raises(ValueError, match=r"placements\[1\]"):
        check_placements(HUMAN, [p, "chest"])
    with pytest.raises(ValueError, match="at least one"):
        check_placements(HUMAN, [])
    with pytest.raises(ValueError, match=r"placements\[0\] \('x'\)\.segment: unknown segment 'tail'"):
        check_placements(HUMAN, [ImuPlacement("x", "tail", np.eye(3), [0, 0, 0])])


def test_surface_distance_signs():
    cap = HUMAN.segments[HUMAN.segment_index("r_shank")].capsules[0]
    inside = ImuPlacement("a", "r_shank", np.eye(3), (cap.p0 + cap.p1) / 2)
    outside = ImuPlacement("a", "r_shank", np.eye(3), (cap.p0 + cap.p1) / 2 + [0, 0.2, 0])
    assert math.isclose(surface_distance(HUMAN, inside), -cap.radius, abs_tol=1e-15)
    assert math.isclose(surface_distance(HUMAN, outside), 0.2 - cap.radius, abs_tol=1e-15)


# ----------------------------------------------------------------------------- TOML dicts
def test_toml_round_trip_is_exact():
    text = tomli_w.dumps(placements_to_dict(PLACED))
    back = placements_from_dict(tomllib.loads(text))
    assert back == PLACED
    d = placements_to_dict(PLACED)
    assert set(d) == {"sensors"} and set(d["sensors"][0]) == {"name", "segment", "role", "R_BS", "position_B"}


def test_dict_accepts_quaternions_and_default_role():
    p = PLACED[3]
    item = {"name": p.name, "segment": p.segment, "q_BS_wxyz": list(-2.0 * p.q_BS_wxyz),
            "position_B": list(p.position_B)}
    (q,) = placements_from_dict({"sensors": [item]})
    np.testing.assert_allclose(q.R_BS, p.R_BS, atol=1e-15)
    assert q.role == "tracking"


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda s: s[1].pop("position_B"), r"sensors\[1\]\.position_B: missing"),
        (lambda s: s[0].__setitem__("R_BS", [[1, 0, 0], [0, 1, 0], [0, 0, 2]]),
         r"sensors\[0\]\.R_BS: expected a rotation"),
        (lambda s: s[2].__setitem__("R_BS", [[1, 0], [0, 1]]), r"sensors\[2\]\.R_BS: expected shape"),
        (lambda s: s[0].__setitem__("q_BS_wxyz", [1, 0, 0, 0]), r"sensors\[0\]\.R_BS: expected exactly one"),
        (lambda s: s[4].__setitem__("colour", "red"), r"sensors\[4\]: unknown fields \['colour'\]"),
        (lambda s: s[3].__setitem__("role", "spare"), r"sensors\[3\]\.role"),
        (lambda s: s[5].__setitem__("position_B", [0, "a", 0]), r"sensors\[5\]\.position_B"),
        (lambda s: s[6].__setitem__("name", s[0]["name"]), r"sensors\[6\]\.name: duplicate"),
        (lambda s: s.__setitem__(0, 3), r"sensors\[0\]: expected a table"),
    ],
)
def test_dict_errors_name_the_field(mutate, match):
    d = placements_to_dict(PLACED)
    mutate(d["sensors"])
    with pytest.raises(ValueError, match=match):
        placements_from_dict(d)


def test_dict_errors_quaternion_and_top_level():
    item = placements_to_dict(PLACED[:1])["sensors"][0]
    item.pop("R_BS")
    item["q_BS_wxyz"] = [0, 0, 0]
    with pytest.raises(ValueError, match=r"sensors\[0\]\.q_BS_wxyz: expected shape \(4,\)"):
        placements_from_dict({"sensors": [item]})
    item["q_BS_wxyz"] = [0, 0, 0, 0]
    with pytest.raises(ValueError, match=r"sensors\[0\]\.q_BS_wxyz: expected a non-zero"):
        placements_from_dict({"sensors": [item]})
    with pytest.raises(ValueError, match="sensors: missing"):
        placements_from_dict({})
    with pytest.raises(ValueError, match="unknown keys"):
        placements_from_dict({"sensors": [], "extra": 1})
    with pytest.raises(ValueError, match="sensors: expected a list"):
        placements_from_dict({"sensors": "pelvis"})
