"""The body's silhouettes drawn the way the tracker drew it: its capsules or its skinned surface.

A RESULT records the shape it was tracked with (``config.tracker.shape``); whatever shows that
body again (the silhouette IoU of :mod:`vimocap.evaluate.image_eval`, the report's overlays)
draws the same shape, so that what a user sees outlined is what was fitted to the images.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from vimocap._validate import check_choice
from vimocap.body.model import BodyModel
from vimocap.body.surface import SHAPES

__all__ = ["BodySilhouettes", "result_shape"]


def result_shape(config: Mapping) -> str:
    """The shape a RESULT's body was tracked as, from its stored configuration (``result.config``);
    ``"capsules"`` for a RESULT written before the surface existed (it names none)."""
    shape = dict(config.get("tracker", {}) or {}).get("shape", "capsules")
    check_choice(shape, "tracker.shape", SHAPES)
    return shape


class BodySilhouettes:
    """Draws ``model`` as ``shape`` (:data:`vimocap.body.surface.SHAPES`): ``self(cameras, poses)`` gives binary
    silhouettes (P, C, H, W) uint8 (1 = body) of poses (P, D) in cameras that share one image size.
    The surface of ``mesh`` is built once, here (:func:`vimocap.body.surface.body_surface`)."""

    def __init__(self, model: BodyModel, shape: str = "capsules") -> None:
        check_choice(shape, "shape", SHAPES)
        self.model = model
        self.shape = shape
        self._surface = None
        if shape == "mesh":
            from vimocap.body.surface import body_surface

            self._surface = body_surface(model)

    def __call__(self, cameras, poses) -> np.ndarray:
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        if self._surface is None:
            from vimocap.vision.render import project_capsules, render_silhouettes

            return render_silhouettes(project_capsules(self.model, cameras, poses))
        from vimocap.body.fk import forward_kinematics
        from vimocap.body.surface import pose_surface
        from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes

        verts = pose_surface(self._surface, forward_kinematics(self.model, poses))
        return render_mesh_silhouettes(project_mesh(verts, self._surface.triangles, cameras))
