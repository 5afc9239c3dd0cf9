"""The exported BVH imported by real Blender (the ``bpy`` module, the ``blender`` extra; skipped where
it is absent), with the import settings docs/export.md gives: the armature has one bone per model
joint, the scene one frame per result frame, and every bone's head is the model's joint centre."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.body import forward_kinematics
from vimocap.export import export_bvh

bpy = pytest.importorskip("bpy", reason="Blender's bpy module (pip install bpy; the blender extra, Python 3.11) "
                                        "is not installed")

from test_export import HUMAN, make_result, smooth_poses  # noqa: E402


@pytest.mark.parametrize("units, scale", [("cm", 0.01), ("m", 1.0)])
def test_blender_imports_the_bvh(tmp_path, units, scale):
    T = 25
    result = make_result(smooth_poses(T, seed=5), np.arange(T) / 50.0)
    path = export_bvh(result, tmp_path / f"walk_{units}.bvh", units=units)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # docs/export.md: Forward -Z, Up Y (the defaults), Scale 0.01 for centimetres, Update Scene FPS
    bpy.ops.import_anim.bvh(filepath=str(path), axis_forward="-Z", axis_up="Y", global_scale=scale,
                            update_scene_fps=True, update_scene_duration=True)
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    assert len(arm.data.bones) == HUMAN.n_segments
    assert {b.name for b in arm.data.bones} == set(HUMAN.joint_names)
    # the frames of the imported action (the importer only ever extends the scene's range)
    first, last = arm.animation_data.action.frame_range
    assert int(round(last - first)) + 1 == T
    assert scene.render.fps / scene.render.fps_base == pytest.approx(50.0)
    _, p_model = forward_kinematics(HUMAN, result.poses)  # (T, S, 3) joint centres, m, Z up
    worst = 0.0
    for k in range(T):
        scene.frame_set(int(round(first)) + k)
        for s, joint in enumerate(HUMAN.joint_names):
            head = arm.matrix_world @ arm.pose.bones[joint].head
            worst = max(worst, float(np.abs(np.array(head) - p_model[k, s]).max()))
    assert worst < 1e-3, f"a bone head is {worst * 1e3:.3f} mm from its joint centre"
