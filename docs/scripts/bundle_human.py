"""Write ``src/vimocap/data/makehuman_body.npz``: the MakeHuman template (topology, skin weights,
layers, hidden masks, rig) and the persons of ``vimocap.body.mesh.BUNDLED_PERSONS`` from the
full data set (``../shared/data/human``, CC0), quantised to keep the package small.

Quantisation: vertex positions and bone heads/tails int16 in units of 0.1 mm (MakeHuman's Y-up
frame, as in the data set); skin weights uint16 in units of 1/65535 (renormalised at load);
triangles int16; bone indices uint8. Run from the repository root:
``python docs/scripts/bundle_human.py [data folder]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from vimocap.body.mesh import BUNDLED_PERSONS

Q = 1e-4  # metres per position unit
WQ = 1.0 / 65535


def main(folder: str = "../shared/data/human") -> None:
    src = Path(folder)
    d = np.load(src / "body.npz")
    s = np.load(src / "subjects.npz")
    persons = list(BUNDLED_PERSONS)
    out = {"persons": np.array(persons, dtype=np.int16), "position_quantum_m": np.float64(Q),
           "weight_quantum": np.float64(WQ), "person_names": s["names"][persons], "height_m": s["height_m"][persons]}
    for prefix, key in (("", "body"), ("tights_", "tights"), ("skirt_", "skirt"), ("eyes_", "eyes")):
        out[f"{prefix}triangles"] = d[f"{prefix}triangles"].astype(np.int16)
        out[f"{prefix}skin_indices"] = d[f"{prefix}skin_indices"].astype(np.uint8)
        out[f"{prefix}skin_weights"] = np.round(d[f"{prefix}skin_weights"] / WQ).astype(np.uint16)
        out[f"{prefix}vertex_part"] = d[f"{prefix}vertex_part"].astype(np.uint8)
        out[f"{prefix}vertices"] = np.round(s[f"{key}_vertices"][persons] / Q).astype(np.int16)
    for k in ("bone_head", "bone_tail"):
        out[k] = s[k][persons].astype(np.float32)
    out["bone_names"] = d["bone_names"]
    out["bone_parents"] = d["bone_parents"].astype(np.int16)
    out["part_names"] = d["part_names"]
    out["body_hidden_by_tights"] = d["body_hidden_by_tights"]
    out["tights_hidden_by_skirt"] = d["tights_hidden_by_skirt"]
    dst = Path("src/vimocap/data/makehuman_body.npz")
    np.savez_compressed(dst, **out)
    print(f"wrote {dst}: {dst.stat().st_size} bytes")


if __name__ == "__main__":
    main(*sys.argv[1:])
