"""Write docs/api.md: the public API (each package's ``__all__``) with the first paragraph of each
docstring and its signature. ``python docs/scripts/api_reference.py [--out docs/api.md]``."""

from __future__ import annotations

import argparse
import importlib
import inspect
from pathlib import Path

PACKAGES = ["vimocap.geometry", "vimocap.ik", "vimocap.stats", "vimocap.body", "vimocap.sensors", "vimocap.manifold",
            "vimocap.vision", "vimocap.perception", "vimocap.calibration", "vimocap.tracking", "vimocap.evaluate", "vimocap.sync",
            "vimocap.session", "vimocap.stages.track", "vimocap.stages.passes", "vimocap.stages.calibrate", "vimocap.stages.subject",
            "vimocap.stages.sync", "vimocap.stages.detect", "vimocap.synth", "vimocap.io", "vimocap.results", "vimocap.export", "vimocap.view",
            "vimocap.report", "vimocap.pipeline", "vimocap.demo", "vimocap.batch"]


def _first_paragraph(doc: str | None) -> str:
    if not doc:
        return "(no docstring)"
    return " ".join(inspect.cleandoc(doc).split("\n\n")[0].split())


def _signature(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return ""


def build() -> str:
    lines = ["# API reference", "", "Generated from the docstrings by `docs/scripts/api_reference.py`; "
             "the full docstrings (shapes, units, frames) are in the source and in `help(...)`.", ""]
    for name in PACKAGES:
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:  # an optional extra that is not installed
            lines += [f"## `{name}`", "", f"(not importable here: {exc})", ""]
            continue
        lines += [f"## `{name}`", "", _first_paragraph(mod.__doc__), ""]
        for attr in getattr(mod, "__all__", []):
            obj = getattr(mod, attr, None)
            if obj is None or not (inspect.isfunction(obj) or inspect.isclass(obj) or callable(obj)):
                continue
            kind = "class" if inspect.isclass(obj) else "def"
            lines.append(f"- **`{attr}`** `{kind}{_signature(obj)}`: {_first_paragraph(getattr(obj, '__doc__', ''))}")
        lines.append("")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "api.md"))
    args = ap.parse_args()
    Path(args.out).write_text(build(), encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
