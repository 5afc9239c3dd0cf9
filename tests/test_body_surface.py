"""The tracker's body surface (vimocap.body.surface): shape space, skeleton, skinning."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid, forward_kinematics
from vimocap.body.humanoid import standing_height
from vimocap.body.model_io import model_from_toml, model_to_toml
from vimocap.body.surface import (
    BodySurface,
    body_surface,
    load_shape_space,
    pose_surface,
    pose_surface_reference,
    surface_model,
)

SPACE = load_shape_space()
coeffs = st.lists(st.floats(-2.0, 2.0), min_size=0, max_size=SPACE.n_components)


def _random_poses(model, n, rng):
    x = rng.normal(0.0, 0.6, (n, model.n_dofs))
    x[:, :3] = rng.normal(0.0, 1.0, (n, 3))
    return x


def test_shape_space_spans_the_persons():
    # the persons' own shapes are the mean plus their coordinates in the full basis: with all
    # five components the space reproduces each person exactly
    full = load_shape_space(n_components=5)
    V0, J0 = full.shape()
    assert V0.shape == (full.person_vertices.shape[1], 3) and J0.shape == (len(full.joint_names), 3)
    verts = full.person_vertices
    # person i is the mean plus a combination of the components: solve for it in weight space
    for i in range(6):
        target = np.eye(6)[i] - full.mean_weights
        c, *_ = np.linalg.lstsq(full.basis_weights.T, target, rcond=None)
        V, _ = full.shape(c)
        assert np.abs(V - verts[i]).max() < 1e-9
    # the first component is the height: its one-sigma shapes differ by centimetres in height
    hi = standing_height(surface_model(SPACE, [1.0]))
    lo = standing_height(surface_model(SPACE, [-1.0]))
    assert abs(hi - lo) > 0.1


def test_load_shape_space_bad_input():
    with pytest.raises(ValueError, match="unknown person"):
        load_shape_space(exclude=("Nobody",))
    with pytest.raises(ValueError, match="n_components"):
        load_shape_space(exclude=("F1_short_slim",), n_components=5)
    with pytest.raises(ValueError, match="at least two persons"):
        load_shape_space(exclude=SPACE.persons[:5])
    with pytest.raises(ValueError, match="coefficients"):
        SPACE.shape([0.0] * (SPACE.n_components + 1))
    with pytest.raises(ValueError, match="coefficients"):
        SPACE.shape([np.nan])


def test_leave_one_out_space_lacks_the_person():
    loo = load_shape_space(exclude=("F2_average",))
    assert "F2_average" not in loo.persons and len(loo.persons) == 5
    k = loo.all_persons.index("F2_average")
    for c in ([0.0], [1.0, -0.5, 0.3], [-2.0, 2.0]):
        w = loo.person_weights(c)
        assert w[k] == 0.0 and abs(w.sum() - 1.0) < 1e-12
    assert not np.allclose(loo.shape()[0], SPACE.shape()[0])
    # a model found in the leave-one-out space means the same surface in the full one
    m = surface_model(loo, [0.7, -1.2, 0.4], 1.68)
    a = pose_surface(body_surface(m, loo), forward_kinematics(m, m.zero_pose()[None]))
    b = pose_surface(body_surface(m, SPACE), forward_kinematics(m, m.zero_pose()[None]))
    assert np.abs(a - b).max() < 1e-12
    with pytest.raises(ValueError, match="person weights"):
        SPACE.shape_of([0.5, 0.1, 0.0, 0.0, 0.0, 0.0])


@settings(max_examples=15, deadline=None)
@given(c=coeffs, h=st.floats(1.4, 2.0))
def test_surface_model_joints_are_the_shape_joints(c, h):
    m = surface_model(SPACE, c, h)
    assert abs(standing_height(m) - h) < 1e-9
    assert m.surface_shape is not None and np.allclose(m.surface_shape, SPACE.person_weights(c))
    assert abs(sum(m.surface_shape) - 1.0) < 1e-12
    # zero-pose joint centres and sites = the shape's joints, scaled uniformly (root at 0)
    from vimocap.body import joint_positions
    jp = joint_positions(m, m.zero_pose()[None])[0]
    _, J = SPACE.shape(c)
    f = h / standing_height(surface_model(SPACE, c))
    assert np.abs(jp - J * f).max() < 1e-6


@settings(max_examples=15, deadline=None)
@given(c=coeffs, h=st.floats(1.4, 2.0))
def test_body_surface_zero_pose_round_trip(c, h):
    m = surface_model(SPACE, c, h)
    s = body_surface(m, SPACE)
    V = pose_surface(s, forward_kinematics(m, m.zero_pose()[None]))[0]
    V0, _ = SPACE.shape(c)
    f = h / standing_height(surface_model(SPACE, c))
    assert np.abs(V - V0 * f).max() < 1e-6  # a micron: the rounding of the scale through standing_height
    assert np.allclose(s.weights.sum(axis=1), 1.0)


@settings(max_examples=20, deadline=None)
@given(c=coeffs, seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6))
def test_pose_surface_matches_reference(c, seed, n):
    m = surface_model(SPACE, c, 1.7)
    s = body_surface(m, SPACE)
    x = _random_poses(m, n, np.random.default_rng(seed))
    fk = forward_kinematics(m, x)
    a, b = pose_surface(s, fk), pose_surface_reference(s, fk)
    assert a.shape == (n, s.n_vertices, 3)
    assert np.abs(a - b).max() < 1e-12


@settings(max_examples=10, deadline=None)
@given(c=coeffs, seed=st.integers(0, 2**31 - 1))
def test_the_coarser_surface_is_the_surface_on_fewer_vertices(c, seed):
    m = surface_model(SPACE, c, 1.7, offset_m=0.01)
    s = body_surface(m, SPACE)
    k = s.coarser
    idx, tri = SPACE.coarser_vertex_index, SPACE.coarser_triangles
    assert k is not None and k.coarser is None and k.n_vertices == idx.size < s.n_vertices / 2
    assert tri.shape[0] < s.triangles.shape[0] / 2 and tri.min() == 0 and tri.max() == idx.size - 1
    fk = forward_kinematics(m, _random_poses(m, 3, np.random.default_rng(seed)))
    # the same skinning rows: posed, the coarser surface's vertices are the surface's, bit for bit
    assert np.array_equal(pose_surface(k, fk), pose_surface(s, fk)[:, idx])
    assert np.abs(pose_surface(k, fk) - pose_surface_reference(k, fk)).max() < 1e-12


def test_the_coarser_surface_is_nearly_closed_and_draws_the_same_body():
    from vimocap.vision.camera import Camera
    from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes

    tri = SPACE.coarser_triangles
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    assert np.mean(count == 2) > 0.97  # the decimation keeps the closed body but for a few seams
    m = surface_model(SPACE, None, 1.7)
    s = body_surface(m, SPACE)
    # the tracker's working resolution (200 px wide), the body about 100 px tall
    K = np.array([[160.0, 0.0, 100.0], [0.0, 160.0, 56.0], [0.0, 0.0, 1.0]])
    cams = [Camera.look_at(f"c{k}", 200, 112, K, [3.0 * np.cos(a), 3.0 * np.sin(a), 1.0], [0.0, 0.0, 0.0])
            for k, a in enumerate((0.0, 1.6))]
    x = m.zero_pose()[None]
    fk = forward_kinematics(m, x)
    full = render_mesh_silhouettes(project_mesh(pose_surface(s, fk), s.triangles, cams))[0]
    coarse = render_mesh_silhouettes(project_mesh(pose_surface(s.coarser, fk), s.coarser.triangles, cams))[0]
    iou = (full & coarse).sum() / (full | coarse).sum()
    assert full.sum() > 1000 and iou > 0.9


def _full_body_in_the_zero_pose(person):
    """The full MakeHuman body of ``person`` (13380 vertices) in the humanoid's zero pose, root at
    the origin, as the bundle script poses it: (MeshBody, (V, 3) vertices)."""
    from vimocap.body.mesh import load_human, skin_vertices
    from vimocap.synth.retarget import MESH_JOINTS, MESH_TO_TRACKER_JOINTS, HumanRetarget, standing_rest_pose

    model = default_humanoid()
    human = load_human(person)
    rt = HumanRetarget(model, human)
    rig = rt.pose(standing_rest_pose(model)[None])
    b = human.body
    full = skin_vertices(b.vertices, b.skin_indices, b.skin_weights, rig.transforms)[0]
    root = next(m for m, t in MESH_TO_TRACKER_JOINTS.items() if t == "root")
    return human, full - rt.mesh_joints(rig)[0][list(MESH_JOINTS).index(root)]


@pytest.mark.parametrize("person", [1, 4])
def test_the_surface_is_a_subset_of_the_full_body_spent_on_the_trunk_and_limbs(person):
    """Every bundled vertex is a vertex of the full MakeHuman body, and the face, hands and feet,
    which hold 65 % of the full body's vertices and are a few pixels each at the working
    resolution, hold at most a quarter of the surface's (the uniform decimation of before kept
    72 % there, 68 vertices on the trunk against 235 on the head). Persons 1 and 4 are in the
    package, so this runs without ../shared/data."""
    from scipy.spatial import cKDTree

    human, full = _full_body_in_the_zero_pose(person)
    ours = SPACE.person_vertices[person]  # the bundle's persons in PERSON_NAMES order
    dist, nearest = cKDTree(full).query(ours)
    assert dist.max() < 2e-3  # the bundle's float32 and the package body's quantum
    part = np.asarray(human.part_names)[human.body.vertex_part]
    detail = np.isin(part, ["head", "hand_l", "hand_r", "foot_l", "foot_r"])
    assert detail.mean() > 0.6 and detail[nearest].mean() <= 0.25
    assert np.sum(part[nearest] == "torso") > 2 * np.sum(part[nearest] == "head")


@pytest.mark.parametrize("person", [1, 4])
def test_the_surface_draws_the_full_makehuman_body(person):
    """The bundled surface draws the full body's silhouette at the tracker's working resolution
    (200 px wide, the body about 90 px tall) over 16 views with IoU >= 0.958 on average and >= 0.93
    in each: this surface's 992 triangles draw it as well as the 1497 of the uniform decimation
    before it did (0.956 and 0.958 on average; 0.959 and 0.960 now)."""
    from vimocap.vision.camera import Camera
    from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes

    human, full = _full_body_in_the_zero_pose(person)
    ours = SPACE.person_vertices[person]
    K = np.array([[160.0, 0.0, 100.0], [0.0, 160.0, 56.0], [0.0, 0.0, 1.0]])
    views = [(a, z) for a in np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False) for z in (0.2, 1.7)]
    cams = [Camera.look_at(f"c{k}", 200, 112, K, [3.0 * np.cos(a), 3.0 * np.sin(a), z], [0.0, 0.0, -0.1])
            for k, (a, z) in enumerate(views)]
    want = render_mesh_silhouettes(project_mesh(full[None], np.asarray(human.body.triangles, np.int64), cams))[0]
    got = render_mesh_silhouettes(project_mesh(ours[None], SPACE.triangles, cams))[0]
    iou = np.array([(w & g).sum() / (w | g).sum() for w, g in zip(want, got)])
    assert want.sum(axis=(1, 2)).min() > 500
    assert iou.mean() >= 0.958 and iou.min() >= 0.93, iou


def test_surface_subset_bad_input():
    s = body_surface(surface_model(SPACE, None, 1.7), SPACE)
    with pytest.raises(ValueError, match="vertex_index"):
        s.subset([0, 1, s.n_vertices], [[0, 1, 2]])
    with pytest.raises(ValueError, match="triangles"):
        s.subset([0, 1, 2], [[0, 1, 3]])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_rigid_vertices_keep_their_distances(seed):
    # a vertex with all its weight on one segment moves rigidly with it
    m = surface_model(SPACE, None, 1.7)
    s = body_surface(m, SPACE)
    rigid = np.flatnonzero(s.weights[:, 0] > 1 - 1e-9)
    seg = s.segments[rigid, 0]
    pick = rigid[seg == m.segment_index("l_shank")][:20]
    x = _random_poses(m, 2, np.random.default_rng(seed))
    V = pose_surface(s, forward_kinematics(m, x))
    d0 = np.linalg.norm(V[0, pick, None] - V[0, None, pick], axis=-1)
    d1 = np.linalg.norm(V[1, pick, None] - V[1, None, pick], axis=-1)
    assert pick.size >= 5 and np.abs(d0 - d1).max() < 1e-9


def test_vertex_flags_follow_the_weights():
    m = surface_model(SPACE)
    s = body_surface(m, SPACE)
    flags = np.zeros(m.n_segments, bool)
    flags[m.segment_index("l_forearm")] = True
    v = s.vertex_flags(flags)
    on = ((s.segments == m.segment_index("l_forearm")) & (s.weights > 0)).any(axis=1)
    assert np.array_equal(v, on) and 0 < v.sum() < s.n_vertices


def test_surface_needs_the_humanoid_topology():
    from vimocap.body.model import BodyModel
    m = default_humanoid()
    small = BodyModel("pelvis_only", m.segments[:1])
    with pytest.raises(ValueError, match="default humanoid's segments"):
        body_surface(small, SPACE)
    with pytest.raises(ValueError, match="surface"):
        pose_surface("not a surface", forward_kinematics(m, m.zero_pose()[None]))
    s = body_surface(m, SPACE)
    assert isinstance(s, BodySurface)
    with pytest.raises(ValueError, match="fk"):
        pose_surface(s, (np.zeros((1, 3, 3, 3)), np.zeros((1, 3, 3))))


def test_surface_shape_round_trips_through_the_model_file():
    m = surface_model(SPACE, [0.25, -1.5, 0.75], 1.73)
    back = model_from_toml(model_to_toml(m))
    assert back.surface_shape == m.surface_shape
    assert model_from_toml(model_to_toml(default_humanoid())).surface_shape is None
    text = model_to_toml(m).replace("surface_shape = [", 'surface_shape = ["a", ')
    with pytest.raises(ValueError, match="surface_shape"):
        model_from_toml(text, "subject.toml")
    with pytest.raises(ValueError, match="surface_shape"):
        BodyModel = type(m)
        BodyModel(m.name, m.segments, m.sites, surface_shape=(np.inf,))


def test_default_humanoid_gets_the_mean_surface_at_its_height():
    m = default_humanoid()
    s = body_surface(m, SPACE)
    V = pose_surface(s, forward_kinematics(m, m.zero_pose()[None]))[0]
    h = V[:, 2].max() - V[:, 2].min()
    # the surface's height is within a few centimetres of the model's standing height (the
    # capsules' top and bottom are not the skin's)
    assert abs(h - standing_height(m)) < 0.08


def _ring_cameras(n=4, width=200, height=112):
    from vimocap.vision.camera import Camera, intrinsic_matrix
    return [Camera.look_at(f"c{i}", width, height, intrinsic_matrix(160, 160, width / 2, height / 2),
                           [4 * np.cos(a), 4 * np.sin(a), 1.2], [0, 0, 0.9])
            for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3)]


@pytest.mark.parametrize("coeffs, height, offset", [([-1.0, 0.5, 0.5], 1.60, 0.0), ([1.0, -0.75, 0.25], 1.82, 0.0),
                                                    ([0.5, 0.5, -0.5], 1.74, 0.03)])
def test_fit_surface_shape_recovers_a_known_shape(coeffs, height, offset):
    """The subject fit from masks alone (the poses known): a shape of the space, its skin pushed
    out by ``offset`` (loose clothing), rendered into four cameras at the working resolution is
    found again from the mean shape at a height 4-12 cm off and no offset: silhouette IoU >= 0.98,
    the height within 1.5 cm, the offset within 1 cm, the zero-pose surface within 1.5 cm RMS."""
    from vimocap.tracking.init import fit_surface_shape, surface_silhouette_iou
    from vimocap.vision.energy import FrameObservation
    from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes

    truth = surface_model(SPACE, coeffs, height, offset_m=offset)
    cams = _ring_cameras()
    rng = np.random.default_rng(0)
    X = np.zeros((4, truth.n_dofs))
    X[:, 2] = 0.92
    X[:, 6:] = rng.normal(0.0, 0.3, (4, truth.n_dofs - 6))
    X[:, 3] = rng.uniform(-3, 3, 4)
    s = body_surface(truth, SPACE)
    masks = render_mesh_silhouettes(project_mesh(pose_surface(s, forward_kinematics(truth, X)), s.triangles, cams))
    assert surface_silhouette_iou(truth, cams, X, masks, SPACE).min() == 1.0
    start = 1.70
    fit, iou = fit_surface_shape(start, cams, X, [FrameObservation(m) for m in masks], space=SPACE)
    before = float(surface_silhouette_iou(surface_model(SPACE, None, start), cams, X, masks, SPACE).mean())
    assert iou >= 0.98 and iou > before
    assert abs(standing_height(fit) - height) < 0.015
    assert abs(fit.surface_offset - offset) < 0.01
    z = [pose_surface(body_surface(m, SPACE), forward_kinematics(m, m.zero_pose()[None]))[0] for m in (fit, truth)]
    assert np.sqrt(np.mean(np.sum((z[0] - z[1]) ** 2, axis=1))) < 0.015


def test_surface_offset_pushes_the_skin_out():
    m = surface_model(SPACE, [0.3], 1.7)
    thick = surface_model(SPACE, [0.3], 1.7, offset_m=0.03)
    assert thick.surface_offset == 0.03 and standing_height(thick) == standing_height(m)
    a = pose_surface(body_surface(m, SPACE), forward_kinematics(m, m.zero_pose()[None]))[0]
    b = pose_surface(body_surface(thick, SPACE), forward_kinematics(m, m.zero_pose()[None]))[0]
    d = np.linalg.norm(b - a, axis=1)
    assert np.allclose(d, 0.03, atol=1e-9)
    assert model_from_toml(model_to_toml(thick)).surface_offset == 0.03
    with pytest.raises(ValueError, match="surface_offset"):
        type(m)(m.name, m.segments, m.sites, surface_offset=0.5)
