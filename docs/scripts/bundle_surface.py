"""Write ``src/vimocap/data/body_surface.npz``: the tracker's body surface (a coarse MakeHuman
mesh skinned to the default humanoid's segments) in the six body shapes of ``../shared/data/human``
(CC0), read by :mod:`vimocap.body.surface`.

Per person, the full MakeHuman body is posed in the humanoid's zero pose (upright, arms hanging,
faces +x) by the synthetic renderer's retargeting (:class:`vimocap.synth.retarget.HumanRetarget`,
MakeHuman's own skin weights), and its joint centres are read off the rig
(:data:`~vimocap.synth.retarget.MESH_TO_TRACKER_JOINTS`). The mean of the six bodies in
MakeHuman's rest (the A-pose, arms clear of the trunk) is decimated once (quadric edge collapse, ``fast-simplification``) to about ``--triangles``
triangles, and each decimated vertex is snapped to the nearest full-mesh vertex, so that every
person's coarse mesh is the same vertex subset of its full mesh (one topology for all shapes).

Where the triangles go: the full mesh spends most of its vertices on the face, the hands and the
feet (4103, 2 x 1602 and 2 x 1070 of 13380), a few pixels each at the tracker's working
resolution, and a decimation that removes about the same share everywhere keeps them so (the
1500-triangle mesh had 220 head vertices against 71 on the trunk). So the decimation measures its
error in a warped copy of the body (:func:`detail_warp`), where the head, the hands and the feet are
shrunk towards their centres by ``--detail-scale`` (the squared error there by its square), and
collapses edges by their error first (:func:`decimate`: passes of a low aggressiveness, then one
pass to the target): the triangles go to the trunk and the limbs, whose outline the silhouette
energy sees.
Each vertex's segment weights are its MakeHuman bone weights summed per humanoid segment (a
blended bone of :data:`~vimocap.synth.retarget.BONE_MAP` splits its weight between its two
segments by its fraction; bones the map leaves out count for their nearest mapped ancestor),
the largest three kept and renormalised.

The coarse working mesh is decimated once more (to about ``--coarse-triangles``, the same way, its
vertices snapped to the nearest coarse-mesh vertex): the *coarser* surface of the first annealing
layers (``AnnealingConfig.coarse_layers``), a vertex subset of the coarse mesh, so that it is
skinned and shaped by the same rows.

Stored (float32 positions, metres, relative to the root joint centre in the zero pose; ``W``):
``triangles`` (F, 3), ``vertex_index`` (V,) rows of the full mesh, ``segments`` (V, 3) segment
indices and ``weights`` (V, 3), ``persons`` (6,) names, ``height_m`` (6,), ``vertices`` (6, V, 3)
and ``joints`` (6, J, 3) in the order of ``joint_names`` (the humanoid's joint position names);
``coarser_vertex_index`` (V',) rows of ``vertices`` and ``coarser_triangles`` (F', 3) into them.

Run from the repository root (needs ``fast-simplification``, in the ``docs`` extra):
``python docs/scripts/bundle_surface.py [--data ../shared/data/human] [--triangles 1000]
[--coarse-triangles 500] [--detail-scale 0.3]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from vimocap.body import default_humanoid
from vimocap.body.mesh import PERSON_NAMES, load_human, skin_vertices
from vimocap.synth.retarget import BONE_MAP, MESH_JOINTS, MESH_TO_TRACKER_JOINTS, HumanRetarget, standing_rest_pose

KEEP = 3  # segment weights kept per vertex


def posed_person(model, person: int, data: Path):
    """(V_full, 3) body vertices and {tracker joint: (3,)} of one person in the zero pose, root at 0."""
    human = load_human(person, data_dir=data)
    rt = HumanRetarget(model, human)
    rig = rt.pose(standing_rest_pose(model)[None])
    b = human.body
    V = skin_vertices(b.vertices, b.skin_indices, b.skin_weights, rig.transforms)[0]
    mj = rt.mesh_joints(rig)[0]
    names = list(MESH_JOINTS)
    joints = {t: mj[names.index(m)] for m, t in MESH_TO_TRACKER_JOINTS.items()}
    root = joints["root"].copy()
    return human, V - root, {k: v - root for k, v in joints.items()}


def segment_weights(model, human) -> np.ndarray:
    """(V_full, S) each body vertex's weight per humanoid segment (see the module docstring)."""
    B = len(human.bone_names)
    S = len(model.segments)
    share = np.zeros((B, S))
    mapped = np.zeros(B, bool)
    for bone, seg, frm, f, _al in BONE_MAP:
        b = human.bone_index(bone)
        share[b, model.segment_index(seg)] += f
        if frm is not None:
            share[b, model.segment_index(frm)] += 1.0 - f
        mapped[b] = True
    for b in range(B):  # parents come first: an unmapped bone takes its parent's (already final) share
        if not mapped[b]:
            share[b] = share[human.bone_parents[b]] if human.bone_parents[b] >= 0 else np.eye(S)[0]
    body = human.body
    return np.einsum("vk,vks->vs", body.skin_weights, share[body.skin_indices])


DETAIL_BONES = ("head", "wrist.L", "wrist.R", "foot.L", "foot.R")  # each with the bones below it


def detail_warp(points, human, scale: float) -> np.ndarray:
    """(V, 3) ``points`` of ``human``'s body with each region of :data:`DETAIL_BONES` shrunk
    towards its centre by ``scale``, blended by the vertices' skin weight on the region (so the
    warp is continuous across the neck, wrists and ankles)."""
    body = human.body
    out = np.array(points, dtype=np.float64)
    B = len(human.bone_names)
    for root in DETAIL_BONES:
        region = np.zeros(B, bool)
        region[human.bone_index(root)] = True
        for b in range(B):  # parents come first
            if human.bone_parents[b] >= 0 and region[human.bone_parents[b]]:
                region[b] = True
        t = (body.skin_weights * region[body.skin_indices]).sum(axis=1)  # (V,) weight on the region
        centre = (points * t[:, None]).sum(axis=0) / t.sum()
        out += (t * (scale - 1.0))[:, None] * (points - centre)
    return out


def decimate(fast_simplification, points, triangles, target: int, *, agg: float = 2.0,
             passes: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """(rows (V',) of ``points``, triangles (F', 3) into those rows) of the mesh decimated to about
    ``target`` triangles, each new vertex snapped to its nearest point. Passes of aggressiveness
    ``agg`` (fast-simplification's threshold schedule: low collapses the edges of least error
    first, but a pass stops before the target) until one gains less than 2 %, then one pass of the
    default aggressiveness to the target."""
    pts = np.array(points, dtype=np.float64)
    tri = np.array(triangles, dtype=np.int64)
    for _ in range(passes):
        if len(tri) <= target:
            break
        n = len(tri)
        pts, tri = fast_simplification.simplify(np.ascontiguousarray(pts), np.ascontiguousarray(tri), target_count=target,
                                                agg=agg)
        if len(tri) > 0.98 * n:
            break
    if len(tri) > target:
        pts, tri = fast_simplification.simplify(np.ascontiguousarray(pts), np.ascontiguousarray(tri), target_count=target)
    idx = cKDTree(points).query(pts)[1]
    uniq, inv = np.unique(idx, return_inverse=True)
    tri = inv[tri]
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    tri = tri[keep]
    # a snapped mesh can gain duplicate triangles (two collapsed onto the same three vertices)
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    return uniq, tri[np.sort(first)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data/human")
    ap.add_argument("--triangles", type=int, default=1000)
    ap.add_argument("--coarse-triangles", type=int, default=500)
    ap.add_argument("--detail-scale", type=float, default=0.3,
                    help="the head, hands and feet shrunk by this for the decimation's error (1: not)")
    ap.add_argument("--out", default="src/vimocap/data/body_surface.npz")
    a = ap.parse_args()
    import fast_simplification

    data = Path(a.data)
    model = default_humanoid()
    names = model.joint_position_names
    posed = [posed_person(model, p, data) for p in range(len(PERSON_NAMES))]
    humans = [h for h, _, _ in posed]
    full = np.stack([v for _, v, _ in posed])  # (6, V_full, 3)
    tri_full = humans[0].body.triangles
    # decimated in MakeHuman's own rest (the A-pose): in the zero pose the arms touch the trunk,
    # and edge collapses there would bridge the gap
    mean = np.mean([h.body.vertices for h in humans], axis=0)
    warped = detail_warp(mean, humans[0], a.detail_scale)
    uniq, tri = decimate(fast_simplification, warped, tri_full, a.triangles)
    coarser_index, coarser_tri = decimate(fast_simplification, warped[uniq], tri, a.coarse_triangles)
    W = segment_weights(model, humans[0])[uniq]
    top = np.argsort(-W, axis=1)[:, :KEEP]
    w = np.take_along_axis(W, top, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    out = {
        "triangles": tri.astype(np.int32), "vertex_index": uniq.astype(np.int32),
        "segments": top.astype(np.int8), "weights": w.astype(np.float32),
        "segment_names": np.array([s.name for s in model.segments]),
        "persons": np.array(PERSON_NAMES), "height_m": np.array([h.height_m for h in humans], dtype=np.float32),
        "vertices": full[:, uniq].astype(np.float32), "joint_names": np.array(names),
        "joints": np.stack([[j[n] for n in names] for _, _, j in posed]).astype(np.float32),
        "coarser_vertex_index": coarser_index.astype(np.int32), "coarser_triangles": coarser_tri.astype(np.int32),
    }
    dst = Path(a.out)
    np.savez_compressed(dst, **out)
    print(f"wrote {dst}: {len(uniq)} vertices, {len(tri)} triangles (the coarser: {len(coarser_index)}, "
          f"{len(coarser_tri)}), {dst.stat().st_size} bytes")


if __name__ == "__main__":
    main()
