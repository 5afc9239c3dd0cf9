"""Vision: the camera model and calibration files (observations, renderer and image energy live beside them).

- :mod:`vimocap.vision.camera`: :class:`Camera` (OpenCV model, ``x_C = R_CW @ x_W + t_CW``), batched
  projection, back-projection, triangulation.
- :mod:`vimocap.vision.calib_io`: calibration readers and writers (vimocap TOML, Pose2Sim TOML,
  OpenCV FileStorage YAML/XML/JSON, Qualisys ``.qca.txt``).
- :mod:`vimocap.vision.mesh_render`, :mod:`vimocap.vision.mesh_energy`: silhouettes and the image
  energy of a posed triangle mesh for many particles and cameras.

The names below are loaded on first use, so that importing one light submodule (e.g.
:mod:`vimocap.vision.video` in a detection worker) does not load the camera model and numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vimocap._lazy import lazy_attributes

if TYPE_CHECKING:
    from vimocap.vision.calib_io import (
        load_calibration,
        load_calibration_metadata,
        read_calibration,
        read_opencv_calibration,
        read_pose2sim_toml,
        read_qualisys_qca,
        save_calibration,
        write_opencv_calibration,
        write_pose2sim_toml,
    )
    from vimocap.vision.camera import MIN_DEPTH, Camera, intrinsic_matrix, triangulate
    from vimocap.vision.mesh_energy import (MeshMovingBase, mesh_image_energy, mesh_image_energy_moving,
                                            mesh_image_energy_reference, mesh_moving_base)
    from vimocap.vision.mesh_render import (ProjectedMesh, project_mesh, project_mesh_reference,
                                            render_mesh_silhouettes, render_mesh_silhouettes_reference,
                                            triangle_flags)
    from vimocap.vision.skinned_energy import (skinned_mesh_energy, skinned_mesh_energy_moving,
                                               skinned_mesh_moving_base)

_WHERE = {**dict.fromkeys(("Camera", "MIN_DEPTH", "intrinsic_matrix", "triangulate"), "vimocap.vision.camera"),
          **dict.fromkeys(("load_calibration", "save_calibration", "load_calibration_metadata", "read_calibration",
                           "read_pose2sim_toml", "write_pose2sim_toml", "read_opencv_calibration",
                           "write_opencv_calibration", "read_qualisys_qca"), "vimocap.vision.calib_io"),
          **dict.fromkeys(("ProjectedMesh", "project_mesh", "project_mesh_reference", "render_mesh_silhouettes",
                           "render_mesh_silhouettes_reference", "triangle_flags"), "vimocap.vision.mesh_render"),
          **dict.fromkeys(("MeshMovingBase", "mesh_image_energy", "mesh_image_energy_moving",
                           "mesh_image_energy_reference", "mesh_moving_base"), "vimocap.vision.mesh_energy"),
          **dict.fromkeys(("skinned_mesh_energy", "skinned_mesh_energy_moving", "skinned_mesh_moving_base"),
                          "vimocap.vision.skinned_energy")}

__all__ = [
    "Camera",
    "MIN_DEPTH",
    "intrinsic_matrix",
    "triangulate",
    "load_calibration",
    "save_calibration",
    "load_calibration_metadata",
    "read_calibration",
    "read_pose2sim_toml",
    "write_pose2sim_toml",
    "read_opencv_calibration",
    "write_opencv_calibration",
    "read_qualisys_qca",
    "ProjectedMesh",
    "project_mesh",
    "project_mesh_reference",
    "render_mesh_silhouettes",
    "render_mesh_silhouettes_reference",
    "triangle_flags",
    "MeshMovingBase",
    "mesh_image_energy",
    "mesh_image_energy_moving",
    "mesh_image_energy_reference",
    "mesh_moving_base",
    "skinned_mesh_energy",
    "skinned_mesh_energy_moving",
    "skinned_mesh_moving_base",
]


__getattr__ = lazy_attributes(__name__, _WHERE, globals())
