"""The ``vimocap`` command line: one entry point with subcommands."""

#: The optional extras of pyproject.toml: what each needs and the module that tells it is installed.
EXTRAS = {"batch": ("dask[distributed]", "dask.distributed"), "view": ("rerun-sdk", "rerun")}


def install_hint(extra: str) -> str:
    """How to install an extra: from a checkout (``pip install -e '.[batch]'``) or from PyPI."""
    return f"pip install -e '.[{extra}]' (in a vimocap checkout) or pip install 'vimocap[{extra}]'"


def require_extra(extra: str) -> None:
    """ValueError naming the extra and how to install it where its package does not import (checked
    before the command writes anything)."""
    import importlib

    package, module = EXTRAS[extra]
    try:
        importlib.import_module(module)
    except ImportError:
        raise ValueError(f"'vimocap {extra}' needs the {extra!r} extra ({package}), which is not installed: "
                         f"{install_hint(extra)}") from None
