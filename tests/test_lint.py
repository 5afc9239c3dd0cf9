"""ruff and mypy, with the settings in pyproject.toml, as tests (CI runs only pytest)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(module: str, *args: str, timeout: float) -> subprocess.CompletedProcess:
    if importlib.util.find_spec(module) is None:
        pytest.fail(f"{module} is not installed: install the test extra (pip install -e '.[test]')", pytrace=False)
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_ruff():
    r = _run("ruff", "check", "src", "tests", "benchmarks", timeout=300)
    assert r.returncode == 0, f"ruff check found problems:\n{r.stdout}{r.stderr}"


def test_mypy():
    # incremental: the cache in .mypy_cache makes later runs a few seconds
    r = _run("mypy", timeout=1200)
    assert r.returncode == 0, f"mypy found problems:\n{r.stdout}{r.stderr}"
