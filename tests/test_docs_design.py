"""docs/design.md is the design document the code refers to: every ``docs/design.md §N`` (or
``§N.M``) reference in src/, tests/, benchmarks/, docs/ and README.md names a heading that exists
there (``## N.`` / ``### N.M``), and nothing refers to the old external design file any more."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DESIGN = REPO / "docs" / "design.md"
SCANNED = ("src", "tests", "benchmarks", "docs", "README.md")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".rst", ".cfg", ".ini", ".yml", ".yaml", ".sh", ".json"}
MAX_BYTES = 1_000_000  # bundled data (motion clips, meshes) is not prose
#: The old external file, spelt so that this test does not find itself.
OLD_NAME = "DESIGN" + ".md"

_SECTION = r"§\d+(?:\.\d+)?"
#: "docs/design.md §5", "docs/design.md §3 and §6", "docs/design.md §6.3, §7"
REFERENCE = re.compile(rf"docs/design\.md\s+({_SECTION}(?:(?:\s*,\s*|\s+and\s+|\s*/\s*){_SECTION})*)")
SECTION_NUMBER = re.compile(r"§(\d+(?:\.\d+)?)")

#: Sections 1-7 keep the numbers the code has referred to since the first design notes.
EXPECTED_SECTIONS = {
    "1": "Frames, units, naming",
    "2": "Body model",
    "3": "Sensors",
    "4": "Active and passive parameters",
    "5": "Sensor noise",
    "6": "Tracking",
    "7": "Calibration and synchronisation",
    "8": "Layers",
}


def design_headings(text: str) -> dict[str, str]:
    """Section number -> title, from ``## N. Title`` and ``### N.M Title`` headings."""
    out = {}
    for m in re.finditer(r"^(#{2,3}) (\d+(?:\.\d+)?)\.? +(.+?)\s*$", text, flags=re.M):
        level, number, title = m.groups()
        if (level == "##") == ("." not in number):
            out[number] = title
    return out


def scanned_files(root: Path):
    """The text files under ``root``'s scanned folders (and README.md), sorted."""
    for name in SCANNED:
        p = root / name
        if p.is_file():
            yield p
        elif p.is_dir():
            for f in sorted(p.rglob("*")):
                if (f.is_file() and f.suffix in TEXT_SUFFIXES and "__pycache__" not in f.parts
                        and f.stat().st_size <= MAX_BYTES):
                    yield f


def reference_problems(root: Path, headings: dict[str, str], skip: tuple[Path, ...] = ()) -> list[str]:
    """``file:line: ...`` for each reference to a missing section and each mention of the old file."""
    problems = []
    for f in scanned_files(root):
        if f.resolve() in skip:
            continue
        try:
            text = f.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        rel = f.relative_to(root)
        for lineno, line in enumerate(text.splitlines(), start=1):
            for m in REFERENCE.finditer(line):
                for number in SECTION_NUMBER.findall(m.group(1)):
                    if number not in headings:
                        want = f"'### {number}'" if "." in number else f"'## {number}.'"
                        problems.append(f"{rel}:{lineno}: docs/design.md §{number} has no heading {want} "
                                        f"in docs/design.md: {line.strip()}")
            if OLD_NAME in line:
                problems.append(f"{rel}:{lineno}: refers to the external {OLD_NAME}; write "
                                f"'docs/design.md §N' instead: {line.strip()}")
    return problems


def test_design_has_the_numbered_sections():
    headings = design_headings(DESIGN.read_text(encoding="utf-8"))
    for number, title in EXPECTED_SECTIONS.items():
        assert number in headings, f"docs/design.md: no heading '## {number}. {title}'"
        assert headings[number].startswith(title), (
            f"docs/design.md: section {number} is '{headings[number]}', expected '{title}...' (the code's "
            f"references rely on the numbering)")


def test_every_design_reference_has_its_section():
    headings = design_headings(DESIGN.read_text(encoding="utf-8"))
    problems = reference_problems(REPO, headings, skip=(Path(__file__).resolve(),))
    assert not problems, "broken design references:\n" + "\n".join(problems)


def test_the_check_finds_broken_references(tmp_path):
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "a.py").write_text('"""Good (docs/design.md §2), broken (docs/design.md §3 and §9)."""\n'
                                           "# see docs/design.md §6.4 and the old " + OLD_NAME + " section 5\n")
    (tmp_path / "README.md").write_text("Design: docs/design.md §2.\n")
    headings = design_headings("## 2. Body model\n\n### 2.1 Shape\n\n## 3. Sensors\n\n## 6. Tracking\n\n"
                               "### 6.1 The optimiser\n\n### Where a new part goes\n")
    assert set(headings) == {"2", "2.1", "3", "6", "6.1"}
    problems = reference_problems(tmp_path, headings)
    assert len(problems) == 3, problems
    assert problems[0].startswith("src/a.py:1: docs/design.md §9 has no heading '## 9.'")
    assert problems[1].startswith("src/a.py:2: docs/design.md §6.4 has no heading '### 6.4'")
    assert problems[2].startswith(f"src/a.py:2: refers to the external {OLD_NAME}")
