"""The numba cache folder follows the source of the kernels (vimocap._runtime.kernel_fingerprint)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from vimocap._runtime import kernel_fingerprint


def _package(root: Path) -> Path:
    pkg = root / "vimocap"
    (pkg / "ik").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "ik" / "__init__.py").write_text("")
    (pkg / "ik" / "limits.py").write_text("LOCK_TOL = 1e-12\n")
    (pkg / "ik" / "kernel.py").write_text("from numba import njit\nfrom vimocap.ik.limits import LOCK_TOL\n\n"
                                          "@njit(cache=True)\ndef f(x):\n    return x > LOCK_TOL\n")
    (pkg / "report.py").write_text("TITLE = 'a report'\n")
    return pkg


def test_the_fingerprint_changes_with_a_kernel_or_what_it_imports_and_not_otherwise(tmp_path):
    pkg = _package(tmp_path)
    first = kernel_fingerprint(pkg)
    assert len(first) == 16 and first == kernel_fingerprint(pkg)
    (pkg / "report.py").write_text("TITLE = 'another report'\n")  # no kernel reads it
    assert kernel_fingerprint(pkg) == first
    (pkg / "ik" / "limits.py").write_text("LOCK_TOL = 1e-10\n")  # frozen into the kernel at compile time
    second = kernel_fingerprint(pkg)
    assert second != first
    kernel = pkg / "ik" / "kernel.py"
    kernel.write_text(kernel.read_text().replace("x > LOCK_TOL", "x >= LOCK_TOL"))
    assert kernel_fingerprint(pkg) not in (first, second)


def test_the_package_sets_a_cache_folder_per_fingerprint_and_a_users_setting_wins(tmp_path):
    import vimocap

    root = Path(vimocap.__file__).resolve().parent
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import os, vimocap; print(os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert Path(out.stdout.strip()) == tmp_path / "vimocap" / "numba" / kernel_fingerprint(root)
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == str(tmp_path / "mine")
