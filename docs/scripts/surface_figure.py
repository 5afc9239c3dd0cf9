"""Write ``docs/img/body_surface.png``: the tracker's bundled body surface drawn as a wireframe, front
and side, for one bundled person in the humanoid's zero pose, optionally beside another bundle
(e.g. an earlier one, to show where its triangles went).

Orthographic views in ``W`` (front: from +x, the person faces +x; side: from +y, the person's
left), 2.4 px per cm; the triangles facing the viewer filled and outlined, far to near.

Run from the repository root: ``PYTHONPATH=src python docs/scripts/surface_figure.py
[--compare OLD.npz] [--person 1] [--out docs/img/body_surface.png]``; an earlier bundle from
git: ``git show f8ccf32:src/vimocap/data/body_surface.npz > /tmp/old.npz``.
"""

from __future__ import annotations

import argparse
import cv2
import numpy as np

from vimocap.body.surface import load_shape_space

SCALE = 240.0  # pixels per metre
SIZE = (460, 220)  # (height, width) of one view


def _view(vertices: np.ndarray, triangles: np.ndarray, axis: int) -> np.ndarray:
    """(H, W, 3) uint8: the mesh's faces turned towards a viewer on world axis ``axis`` (0: +x, in
    front of the person; 1: +y, on the person's left), Z up, orthographic."""
    h, w = SIZE
    img = np.full((h, w, 3), 255, np.uint8)
    # image right is forward x up: +y seen from +x, -x seen from +y
    u = w / 2 + SCALE * (vertices[:, 1] if axis == 0 else -vertices[:, 0])
    z = vertices[:, 2]
    v = h - 10 - SCALE * (z - z.min())
    px = np.round(np.stack([u, v], axis=1) * 16).astype(np.int32)  # 4 fractional bits for cv2's shift
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    facing = np.cross(b - a, c - a)[:, axis] > 0  # counter-clockwise seen from outside: outward normals
    depth = (a + b + c)[:, axis]
    for t in triangles[facing][np.argsort(depth[facing])]:  # far to near
        cv2.fillPoly(img, [px[t]], (205, 215, 235), lineType=cv2.LINE_AA, shift=4)
        cv2.polylines(img, [px[t]], True, (90, 90, 90), 1, lineType=cv2.LINE_AA, shift=4)
    return img


def _panel(vertices, triangles, label: str) -> np.ndarray:
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(triangles, dtype=np.int64)
    img = np.concatenate([_view(V, F, 0), _view(V, F, 1)], axis=1)
    text = f"{label}: {len(F)} triangles, {len(V)} vertices"
    cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", help="another body_surface.npz, drawn first")
    ap.add_argument("--person", type=int, default=1, help="bundled person (default 1, F2_average)")
    ap.add_argument("--out", default="docs/img/body_surface.png")
    a = ap.parse_args()
    ours = load_shape_space()
    panels = []
    if a.compare:
        other = np.load(a.compare)
        panels.append(_panel(other["vertices"][a.person], other["triangles"], "compared"))
    panels.append(_panel(ours.person_vertices[a.person], ours.triangles, "bundled"))
    cv2.imwrite(a.out, np.concatenate(panels, axis=1), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
