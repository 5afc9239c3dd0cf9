"""Body models to and from TOML files.

Layout (units in the key names; all vectors in ``W`` at the zero pose unless said otherwise)::

    format = "vimocap.body_model"
    version = 1
    name = "deepmimic_humanoid"

    surface_shape = [0.2, 0.1, 0.3, 0.1, 0.2, 0.1]  # optional: the body surface's shape (vimocap.body.surface)
    surface_offset_m = 0.02           # optional: the surface pushed out along its normals

    [[segments]]                      # root first, parents before children
    name = "pelvis"                   # the root has no 'parent' key
    offset_m = [0.0, 0.0, 0.0]        # joint centre minus the parent's joint centre
    rest_R_WB = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]   # optional, R_WB(0)
    capsules = [{ p0_m = [0.0, 0.0, 0.07], p1_m = [0.0, 0.0, 0.07], radius_m = 0.09 }]  # segment frame
    [segments.joint]
    name = "root"
    type = "root"                     # root | ball3 | hinge
    axes = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
    axis_labels = ["rz", "ry", "rx"]
    lower_rad = [-inf, -3.14159, -3.14159]
    upper_rad = [inf, 3.14159, 3.14159]
    translation_lower_m = [-inf, -inf, -inf]   # root only, optional
    translation_upper_m = [inf, inf, inf]

    [[sites]]
    name = "head_top"
    segment = "head"
    position_m = [0.0, 0.0, 0.2775]   # segment frame

Loading validates everything and raises ``ValueError`` naming the file and the field
(``segments[4] (r_shank).joint.axes: ...``); unknown keys are errors (they are usually typos).
Floats are written with ``repr``, so a save/load round trip is exact.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tomllib
from pathlib import Path

import numpy as np

from vimocap.body.model import BodyModel, Capsule, Joint, Segment, Site

logger = logging.getLogger(__name__)

__all__ = ["FORMAT", "VERSION", "model_to_dict", "model_from_dict", "model_to_toml", "model_from_toml",
           "save_model", "load_model"]

FORMAT = "vimocap.body_model"
VERSION = 1

_SEGMENT_KEYS = {"name", "parent", "offset_m", "rest_R_WB", "capsules", "joint"}
_JOINT_KEYS = {"name", "type", "axes", "axis_labels", "lower_rad", "upper_rad", "translation_lower_m",
               "translation_upper_m"}
_CAPSULE_KEYS = {"p0_m", "p1_m", "radius_m"}
_SITE_KEYS = {"name", "segment", "position_m"}


def _lst(a) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


def model_to_dict(model: BodyModel) -> dict:
    """The model as plain Python data in the TOML layout (see the module docstring)."""
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    segs = []
    for s in model.segments:
        j = s.joint
        jd = {"name": j.name, "type": j.type, "axes": _lst(j.axes), "axis_labels": list(j.axis_labels),
              "lower_rad": _lst(j.lower), "upper_rad": _lst(j.upper)}
        if j.type == "root":
            jd["translation_lower_m"] = _lst(j.translation_lower)
            jd["translation_upper_m"] = _lst(j.translation_upper)
        sd: dict[str, object] = {"name": s.name}
        if s.parent is not None:
            sd["parent"] = s.parent
        sd["offset_m"] = _lst(s.offset)
        sd["rest_R_WB"] = _lst(s.rest_R_WB)
        sd["capsules"] = [{"p0_m": _lst(c.p0), "p1_m": _lst(c.p1), "radius_m": float(c.radius)} for c in s.capsules]
        sd["joint"] = jd
        segs.append(sd)
    sites = [{"name": st.name, "segment": st.segment, "position_m": _lst(st.position)} for st in model.sites]
    out = {"format": FORMAT, "version": VERSION, "name": model.name, "segments": segs, "sites": sites}
    if model.surface_shape is not None:
        out["surface_shape"] = list(model.surface_shape)
    if model.surface_offset != 0.0:
        out["surface_offset_m"] = model.surface_offset
    return out


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            raise ValueError("model: NaN cannot be written")
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # names are validated to plain characters; JSON escapes are TOML escapes
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items()) + " }"
    raise ValueError(f"model: cannot write a {type(v).__name__} to TOML")


def model_to_toml(model: BodyModel) -> str:
    """The model as TOML text (compact inline arrays; see the module docstring)."""
    d = model_to_dict(model)
    lines = [f"# vimocap body model: {len(d['segments'])} segments, {model.n_dofs} DoF.",
             "# Metres and radians; vectors in the world frame W (Z up) at the zero pose, capsules and sites",
             "# in the segment frame.",
             f"format = {_fmt(d['format'])}", f"version = {d['version']}", f"name = {_fmt(d['name'])}"]
    if "surface_shape" in d:
        lines.append(f"surface_shape = {_fmt(d['surface_shape'])}   # body surface: person weights (vimocap.body.surface)")
    if "surface_offset_m" in d:
        lines.append(f"surface_offset_m = {_fmt(d['surface_offset_m'])}")
    lines.append("")
    for sd in d["segments"]:
        lines.append("[[segments]]")
        for k, v in sd.items():
            if k != "joint":
                lines.append(f"{k} = {_fmt(v)}")
        lines.append("[segments.joint]")
        for k, v in sd["joint"].items():
            lines.append(f"{k} = {_fmt(v)}")
        lines.append("")
    for st in d["sites"]:
        lines.append("[[sites]]")
        for k, v in st.items():
            lines.append(f"{k} = {_fmt(v)}")
        lines.append("")
    return "\n".join(lines)


def _req(d: dict, key: str, path: str):
    if key not in d:
        raise ValueError(f"{path}.{key}: missing")
    return d[key]


def _check_keys(d, allowed: set[str], path: str) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"{path}: expected a table, got {type(d).__name__}")
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; expected keys from {sorted(allowed)}")


def _str(v, path: str) -> str:
    if not isinstance(v, str):
        raise ValueError(f"{path}: expected a string, got {v!r}")
    return v


def _construct(cls, path: str, rename: dict[str, str], **kw):
    """Call a dataclass constructor; its ValueError starts with the field name, which is renamed
    to the TOML key and prefixed with the table's path."""
    try:
        return cls(**kw)
    except ValueError as exc:
        msg = str(exc)
        for a, b in rename.items():
            if msg.startswith(a + ":") or msg.startswith(a + "/"):
                msg = b + msg[len(a):]
                break
        raise ValueError(f"{path}.{msg}") from None


_JOINT_RENAME = {"lower": "lower_rad", "upper": "upper_rad", "translation_lower": "translation_lower_m",
                 "translation_upper": "translation_upper_m"}


def model_from_dict(d: dict, source: str = "<dict>") -> BodyModel:
    """Build and validate a model from data in the TOML layout; errors name ``source`` and the field."""
    try:
        return _model_from_dict(d)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def _model_from_dict(d: dict) -> BodyModel:
    _check_keys(d, {"format", "version", "name", "segments", "sites", "surface_shape", "surface_offset_m"}, "model")
    if d.get("format") != FORMAT:
        raise ValueError(f"format: expected {FORMAT!r}, got {d.get('format')!r}")
    if d.get("version") != VERSION:
        raise ValueError(f"version: expected {VERSION}, got {d.get('version')!r}")
    name = _str(_req(d, "name", "model"), "name")
    segs_in = _req(d, "segments", "model")
    if not isinstance(segs_in, list):
        raise ValueError(f"segments: expected an array of tables, got {type(segs_in).__name__}")
    segments = []
    for i, sd in enumerate(segs_in):
        path = f"segments[{i}]"
        _check_keys(sd, _SEGMENT_KEYS, path)
        sname = _str(_req(sd, "name", path), f"{path}.name")
        path = f"segments[{i}] ({sname})"
        jd = _req(sd, "joint", path)
        jpath = f"{path}.joint"
        _check_keys(jd, _JOINT_KEYS, jpath)
        labels = _req(jd, "axis_labels", jpath)
        if not isinstance(labels, list):
            raise ValueError(f"{jpath}.axis_labels: expected an array of strings, got {labels!r}")
        joint = _construct(
            Joint, jpath, _JOINT_RENAME,
            name=_str(_req(jd, "name", jpath), f"{jpath}.name"), type=_str(_req(jd, "type", jpath), f"{jpath}.type"),
            axes=_req(jd, "axes", jpath), axis_labels=tuple(labels), lower=_req(jd, "lower_rad", jpath),
            upper=_req(jd, "upper_rad", jpath), translation_lower=jd.get("translation_lower_m"),
            translation_upper=jd.get("translation_upper_m"),
        )
        caps_in = sd.get("capsules", [])
        if not isinstance(caps_in, list):
            raise ValueError(f"{path}.capsules: expected an array of tables, got {type(caps_in).__name__}")
        caps = []
        for c, cd in enumerate(caps_in):
            cpath = f"{path}.capsules[{c}]"
            _check_keys(cd, _CAPSULE_KEYS, cpath)
            caps.append(_construct(Capsule, cpath, {"p0": "p0_m", "p1": "p1_m", "radius": "radius_m"},
                                   p0=_req(cd, "p0_m", cpath), p1=_req(cd, "p1_m", cpath),
                                   radius=_req(cd, "radius_m", cpath)))
        parent = sd.get("parent")
        if parent is not None:
            parent = _str(parent, f"{path}.parent")
        kw = {"name": sname, "parent": parent, "joint": joint, "offset": _req(sd, "offset_m", path),
              "capsules": tuple(caps)}
        if "rest_R_WB" in sd:
            kw["rest_R_WB"] = sd["rest_R_WB"]
        segments.append(_construct(Segment, path, {"offset": "offset_m"}, **kw))
    sites_in = d.get("sites", [])
    if not isinstance(sites_in, list):
        raise ValueError(f"sites: expected an array of tables, got {type(sites_in).__name__}")
    sites = []
    for i, st in enumerate(sites_in):
        path = f"sites[{i}]"
        _check_keys(st, _SITE_KEYS, path)
        sites.append(_construct(Site, path, {"position": "position_m"},
                                name=_str(_req(st, "name", path), f"{path}.name"),
                                segment=_str(_req(st, "segment", path), f"{path}.segment"),
                                position=_req(st, "position_m", path)))
    shape = d.get("surface_shape")
    if shape is not None and (not isinstance(shape, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in shape)):
        raise ValueError(f"surface_shape: expected an array of numbers, got {shape!r}")
    off = d.get("surface_offset_m", 0.0)
    if isinstance(off, bool) or not isinstance(off, (int, float)):
        raise ValueError(f"surface_offset_m: expected metres, got {off!r}")
    return BodyModel(name, tuple(segments), tuple(sites), surface_shape=None if shape is None else tuple(shape),
                     surface_offset=float(off))


def model_from_toml(text: str, source: str = "<toml>") -> BodyModel:
    """Parse and validate a model from TOML text."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML ({exc})") from None
    return model_from_dict(d, source)


def save_model(model: BodyModel, path: str | os.PathLike) -> Path:
    """Write the model to a TOML file; returns the path."""
    p = Path(path)
    p.write_text(model_to_toml(model), encoding="utf-8")
    logger.info("saved body model %s to %s", model.name, p)
    return p


def load_model(path: str | os.PathLike) -> BodyModel:
    """Read and validate a model TOML file (errors name the file and the field)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"path: cannot read body model file {str(p)!r} ({exc.strerror})") from None
    return model_from_toml(text, source=str(p))
