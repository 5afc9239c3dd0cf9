"""The package's layer order (docs/design.md §8): a package imports only from its own layer or
lower ones, and the packages import each other without cycles. Every import is read from the
source, the ones inside functions included, so a late import cannot hide an upward edge."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "vimocap"

#: lowest first; a package may import from its own layer and any lower one
LAYERS: tuple[tuple[str, ...], ...] = (
    ("__init__", "_validate", "_files", "_runtime", "_lazy"),  # __init__: vimocap/__init__.py, run by every import
    ("geometry",),
    ("stats", "ik"),
    ("body",),
    ("manifold", "sensors", "vision", "io"),
    ("tracking", "calibration", "sync", "perception"),
    ("session",),
    ("results",),
    ("evaluate", "export", "synth"),
    ("stages", "precompile"),
    ("pipeline", "demo", "batch", "report", "view"),
    ("cli",),
)
LAYER_OF = {pkg: k for k, layer in enumerate(LAYERS) for pkg in layer}


def _package_of(path: Path) -> str:
    rel = path.relative_to(SRC).parts
    return rel[0].removesuffix(".py")


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, imported vimocap package) for every import in the file, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}:{node.lineno}: relative import; the layer check reads absolute ones")
            names = [node.module or ""]
            if node.module == "vimocap":  # from vimocap import pipeline / __version__
                names = [f"vimocap.{a.name}" if (SRC / a.name).is_dir() or (SRC / f"{a.name}.py").is_file()
                         else "vimocap.__init__" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "vimocap" and len(parts) > 1:
                out.append((node.lineno, parts[1]))
    return out


def package_graph() -> dict[str, dict[str, list[str]]]:
    """{package: {imported package: ["file:line", ...]}} over src/vimocap, self-edges left out."""
    graph: dict[str, dict[str, list[str]]] = {}
    for path in sorted(SRC.rglob("*.py")):
        pkg = _package_of(path)
        for line, target in imports_of(path):
            if target != pkg:
                graph.setdefault(pkg, {}).setdefault(target, []).append(f"{path.relative_to(SRC)}:{line}")
    return graph


def upward_edges(graph, layer_of) -> list[str]:
    bad = []
    for pkg, targets in graph.items():
        for target, where in targets.items():
            if layer_of[target] > layer_of[pkg]:
                bad.append(f"{pkg} (layer {layer_of[pkg]}) imports {target} (layer {layer_of[target]}) at "
                           f"{', '.join(where)}")
    return bad


def cycles(graph) -> list[list[str]]:
    """The package-level cycles (as paths), by depth-first search."""
    found, state = [], {}

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, {})):
            if state.get(nxt) == 1:
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return found


def test_every_package_has_a_layer():
    packages = {_package_of(p) for p in SRC.rglob("*.py")}
    missing = sorted(packages - set(LAYER_OF))
    assert not missing, f"packages with no layer in tests/test_layers.py and docs/design.md §8: {missing}"


def test_no_import_from_a_lower_layer_to_a_higher_one():
    bad = upward_edges(package_graph(), LAYER_OF)
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_no_import_cycle_between_packages():
    found = cycles(package_graph())
    assert not found, "import cycles between packages:\n" + "\n".join(" -> ".join(c) for c in found)


def test_the_checks_catch_an_upward_import_and_a_cycle(tmp_path):
    # the checker itself: a function-level upward import and a two-package cycle are found
    f = tmp_path / "mod.py"
    f.write_text("def f():\n    from vimocap.stages.track import track_session\n    import vimocap.cli.main\n")
    assert imports_of(f) == [(2, "stages"), (3, "cli")]
    graph = {"tracking": {"stages": ["tracking/x.py:2"]}, "stages": {"tracking": ["stages/y.py:1"]}}
    assert upward_edges(graph, LAYER_OF) == ["tracking (layer 5) imports stages (layer 9) at tracking/x.py:2"]
    assert cycles(graph) == [["stages", "tracking", "stages"]]
    with pytest.raises(AssertionError, match="relative import"):
        g = tmp_path / "rel.py"
        g.write_text("from . import x\n")
        imports_of(g)


def test_layers_match_docs_design():
    text = (SRC.parents[1] / "docs" / "design.md").read_text(encoding="utf-8")
    section = text.split("## 8.", 1)[1] if "## 8." in text else ""
    missing = [pkg for pkg in LAYER_OF if pkg != "__init__" and f"`{pkg}`" not in section]
    assert section and not missing, f"docs/design.md §8 does not name the layers of {missing or 'any package'}"
