"""The tracking options every tracking command shares (``track``, ``batch``, ``demo``,
``calibrate --heading-pass``), made from the configuration tree
(:class:`vimocap.stages.track.TrackConfig`): each flag names a path in the tree, its help is the
field's one-line doc and its default the tree's.

Precedence: the tree's defaults (or the command's base), then ``--config FILE`` (a saved
configuration, or a RESULT folder / its result.toml: the configuration it was made with), then
the flags given, then each ``--set PATH=VALUE`` (any field of the tree, e.g.
``--set tracker.pose_prior.weight=0.05``).
"""

from __future__ import annotations

import argparse
import dataclasses
import tomllib
import typing
from pathlib import Path

from vimocap.body.surface import SHAPES
from vimocap.stages.track import INIT_METHODS, SUBJECT_METHODS, TrackConfig, config_from_table
from vimocap.tracking.config import MODES

__all__ = ["OPTIONS", "add_tracking_options", "tracking_config", "read_config_file", "value_at"]

#: (flag, path in the tree, extra argparse arguments): the options of every tracking command
OPTIONS: tuple[tuple[str, str, dict], ...] = (
    ("--shape", "tracker.shape", {"choices": SHAPES}),
    ("--particles", "tracker.annealing.particles", {}),
    ("--layers", "tracker.annealing.layers", {}),
    ("--refine-particles", "tracker.refine.particles", {}),
    ("--refine-layers", "tracker.refine.layers", {}),
    ("--keypoints", "tracker.energy.keypoints", {"metavar": "WEIGHT"}),
    ("--twist-motion", "tracker.twist_motion.weight", {"metavar": "WEIGHT"}),
    ("--offset-rate", "tracker.imu.offset_rate", {"metavar": "RATE"}),
    ("--heading-rate", "tracker.imu.heading_rate", {"metavar": "RATE"}),
    ("--width", "inputs.working_width", {}),
    ("--step", "inputs.step", {}),
    ("--start", "inputs.start", {"metavar": "SECONDS"}),
    ("--end", "inputs.end", {"metavar": "SECONDS"}),
    ("--masks", "inputs.masks", {"choices": ("auto", "files", "background")}),
    ("--edges", "inputs.edges", {"choices": ("mask", "image", "none")}),
    ("--imu-window", "inputs.imu_window", {"metavar": "SECONDS"}),
    ("--subject", "subject", {"choices": SUBJECT_METHODS}),
    ("--init", "first_pose.method", {"choices": tuple(m for m in INIT_METHODS if m != "truth")}),
    ("--init-refine", "first_pose.refine", {}),
    ("--init-restarts", "first_pose.restarts", {}),
    ("--passes", "passes", {"choices": (1, 2)}),
    ("--seed", "seed", {}),
    ("--checkpoint-every", "checkpoint_every", {}),
)


def _leaf(path: str):
    """(owning dataclass, field, type) of the dotted ``path`` in :class:`TrackConfig`."""
    cls = TrackConfig
    *heads, last = path.split(".")
    for h in heads:
        cls = typing.get_type_hints(cls)[h]
    f = {f.name: f for f in dataclasses.fields(cls)}[last]
    return cls, f, typing.get_type_hints(cls)[last]


def value_at(config, path: str):
    """The value at the dotted ``path`` of a configuration tree."""
    for part in path.split("."):
        config = getattr(config, part)
    return config


def _scalar_type(t):
    args = [a for a in typing.get_args(t) if a is not type(None)] or [t]
    return args[0]


def add_tracking_options(parser: argparse.ArgumentParser, base: TrackConfig | None = None, *,
                         mode: bool = True) -> None:
    """The shared options (:data:`OPTIONS`), ``--config`` and ``--set``; with ``mode`` also
    ``--mode``. ``base``: the defaults shown (the tree's where None). Every option defaults to
    "not given" (:func:`tracking_config` fills it from the file or the base)."""
    base = TrackConfig() if base is None else base
    g = parser.add_argument_group("tracking (the configuration tree; docs/design.md)")
    if mode:
        g.add_argument("--mode", choices=MODES, default=argparse.SUPPRESS,
                       help=f"tracking mode (default {base.tracker.mode})")
    for flag, path, extra in OPTIONS:
        _, f, t = _leaf(path)
        default = value_at(base, path)
        kind = _scalar_type(t)
        kw = dict(extra)
        if "choices" in kw and all(isinstance(c, int) for c in kw["choices"]):
            kw["type"] = int
        elif "choices" not in kw:
            kw["type"] = kind
            kw.setdefault("metavar", "N" if kind is int else ("X" if kind is float else "VALUE"))
        shown = "none" if default is None else default
        g.add_argument(flag, dest=path, default=argparse.SUPPRESS,
                       help=f"{f.metadata.get('doc', '')} (default {shown}; {path})".replace("%", "%%"), **kw)
    g.add_argument("--config", dest="config_file", metavar="FILE", default=None,
                   help="a saved configuration (TOML), or a RESULT folder / its result.toml: the configuration "
                        "it was made with (the flags given override it)")
    g.add_argument("--set", dest="config_set", metavar="PATH=VALUE", action="append", default=[],
                   help="set any field of the tree, e.g. tracker.pose_prior.weight=0.05 (a TOML value; "
                        "repeatable; overrides the flags)")


def read_config_file(path) -> dict:
    """The configuration table of a TOML file: a saved configuration, or a RESULT's result.toml (its
    ``[config]``), or a RESULT folder. ValueError naming the file."""
    from vimocap.results.format import RESULT_FILE, RESULT_FORMAT

    p = Path(path)
    if p.is_dir():
        p = p / RESULT_FILE
    if not p.is_file():
        raise ValueError(f"--config {path}: no such file (a configuration TOML or a RESULT folder)")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"--config {p}: not a TOML file ({exc})") from None
    if doc.get("format") == RESULT_FORMAT:  # a RESULT: the configuration it was made with
        return dict(doc.get("config", {}))
    return doc


def _set_path(table: dict, path: str, value) -> None:
    *heads, last = path.split(".")
    for h in heads:
        table = table.setdefault(h, {})
        if not isinstance(table, dict):
            raise ValueError(f"--set {path}: {h} is not a table")
    table[last] = value


def _parse_set(item: str) -> tuple[str, object]:
    if "=" not in item:
        raise ValueError(f"--set {item!r}: expected PATH=VALUE, e.g. tracker.pose_prior.weight=0.05")
    path, raw = (s.strip() for s in item.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word: a string (mode = video)
    return path, value


def tracking_config(args, base: TrackConfig | None = None) -> TrackConfig:
    """The :class:`TrackConfig` of parsed arguments (precedence in the module docstring)."""
    base = TrackConfig() if base is None else base
    cfg = base
    file = getattr(args, "config_file", None)
    if file is not None:
        cfg = config_from_table(read_config_file(file), base=base)
    table: dict = {}
    given = vars(args)
    if "mode" in given:
        _set_path(table, "tracker.mode", given["mode"])
    for _, path, _ in OPTIONS:
        if path in given:
            _set_path(table, path, given[path])
    for item in getattr(args, "config_set", None) or []:
        path, value = _parse_set(item)
        _set_path(table, path, value)
    return config_from_table(table, base=cfg) if table else cfg
