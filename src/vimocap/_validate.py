"""Boundary validation shared by every public function.

Public functions check shapes and finiteness once and raise ``ValueError``
naming the argument, the expected and the actual value; inner kernels then
assume valid input.
"""

from __future__ import annotations

import numpy as np


def as_float_array(x, name: str) -> np.ndarray:
    """Return ``x`` as a float64 array, rejecting non-numeric input."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a numeric array, got {type(x).__name__} ({exc})") from None
    return arr


def check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        first = tuple(int(i) for i in bad[0]) if bad.size else ()
        raise ValueError(f"{name}: expected finite values, found NaN or inf (first at index {first})")


def check_trailing_shape(x, trailing: tuple[int, ...], name: str, *, finite: bool = True) -> np.ndarray:
    """Convert to float64 and check the trailing shape, e.g. ``(3,)`` or ``(3, 3)``."""
    arr = as_float_array(x, name)
    k = len(trailing)
    if arr.ndim < k or arr.shape[arr.ndim - k:] != tuple(trailing):
        want = "(..., " + ", ".join(str(t) for t in trailing) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if finite:
        check_finite(arr, name)
    return arr


def check_vectors(x, name: str, dim: int = 3, *, finite: bool = True) -> np.ndarray:
    return check_trailing_shape(x, (dim,), name, finite=finite)


def check_matrices(x, name: str, dim: int = 3, *, finite: bool = True) -> np.ndarray:
    return check_trailing_shape(x, (dim, dim), name, finite=finite)


def check_unit_axes(x, name: str, *, eps: float = 1e-12) -> np.ndarray:
    """Check (..., 3) axes are non-zero and return them normalised to unit length.

    Non-unit axes are normalised (not rejected); zero-length axes raise.
    """
    arr = check_vectors(x, name)
    norm = np.linalg.norm(arr, axis=-1, keepdims=True)
    if np.any(norm <= eps):
        bad = np.argwhere(norm[..., 0] <= eps)
        first = tuple(int(i) for i in bad[0]) if bad.size else ()
        raise ValueError(f"{name}: zero-length axis (norm <= {eps:g}) at index {first}; axes must be non-zero "
                         "(non-unit axes are normalised)")
    return arr / norm


def readonly(a, dtype=np.float64) -> np.ndarray:
    """A read-only copy of ``a`` as ``dtype``: the arrays frozen dataclasses hold."""
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def readonly_view(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (no copy). Why: numba compiles a kernel once per argument type and
    a read-only array is another type, so inputs that arrive read-only from one caller (a frozen
    dataclass's arrays) and writeable from another are passed through this, one compile each."""
    view = a.view()
    view.setflags(write=False)
    return view


def check_exact_shape(value, shape: tuple[int, ...], name: str, *, allow_inf: bool = False) -> np.ndarray:
    """``value`` as float64 of exactly ``shape`` (no batch), finite (inf allowed if asked)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected numbers of shape {shape}, got {value!r} ({exc})") from None
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        raise ValueError(f"{name}: expected finite values{' (inf allowed)' if allow_inf else ''}, got {arr.tolist()}")
    return arr


def check_positive(value, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return v


def check_int(value, name: str, minimum: int | None = None, maximum: int | None = None, *,
              optional: bool = False) -> int | None:
    """An integer (not a bool, not a float) in [minimum, maximum]; None passes where ``optional``."""
    if value is None and optional:
        return None
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum):
        return int(value)
    rng = (f" >= {minimum}" if maximum is None else f" in [{minimum}, {maximum}]") if minimum is not None else (
        "" if maximum is None else f" <= {maximum}")
    raise ValueError(f"{name}: expected {'None or ' if optional else ''}an integer{rng}, got {value!r}")


def check_number(value, name: str, low: float | None = None, high: float | None = None, *,
                 low_open: bool = False, high_open: bool = False, optional: bool = False) -> float | None:
    """A finite real number (not a bool) in [low, high] (``low_open`` / ``high_open``: the bound
    itself excluded); None passes where ``optional``."""
    if value is None and optional:
        return None
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if ok and np.isfinite(value) and (low is None or (value > low if low_open else value >= low)) and (
            high is None or (value < high if high_open else value <= high)):
        return float(value)
    if low is not None and high is not None:
        where = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        where = f" {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        where = f" {'<' if high_open else '<='} {high:g}"
    else:
        where = ""
    raise ValueError(f"{name}: expected {'None or ' if optional else ''}a finite number{where}, got {value!r}")


def check_bool(value, name: str) -> bool:
    """True or False (not 0 / 1, not a string), else ValueError."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name}: expected True or False, got {value!r}")


def check_choice(value, name: str, choices) -> str:
    """One of ``choices`` (compared with ==), else ValueError listing them."""
    if value in tuple(choices):
        return value
    raise ValueError(f"{name}: expected one of {tuple(choices)}, got {value!r}")


def check_unique_names(names, name: str) -> list[str]:
    """Non-empty strings without repeats, else ValueError naming the first repeat."""
    out = list(names)
    seen: set = set()
    for n in out:
        if not isinstance(n, str) or not n:
            raise ValueError(f"{name}: expected non-empty names, got {n!r}")
        if n in seen:
            raise ValueError(f"{name}: expected unique names, {n!r} is given twice")
        seen.add(n)
    return out


def broadcast_batch(*arrays_and_trailing, names: tuple[str, ...]):
    """Broadcast the leading (batch) dimensions of several arrays.

    Pass pairs ``(array, n_trailing_dims)``; returns the broadcast arrays and the batch shape.
    """
    batch_shapes = []
    for (arr, k), _ in zip(arrays_and_trailing, names):
        batch_shapes.append(arr.shape[: arr.ndim - k])
    try:
        batch = np.broadcast_shapes(*batch_shapes)
    except ValueError:
        desc = ", ".join(f"{n} batch {s}" for n, s in zip(names, batch_shapes))
        raise ValueError(f"batch dimensions do not broadcast: {desc}") from None
    out = [np.broadcast_to(arr, batch + arr.shape[arr.ndim - k:]) for (arr, k) in arrays_and_trailing]
    return out, batch


def as_rng(rng) -> np.random.Generator:
    """Accept ``None``, an int seed, a SeedSequence or a Generator; return a Generator."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer, np.random.SeedSequence)):
        return np.random.default_rng(rng)
    raise ValueError(f"rng: expected None, an int seed or numpy.random.Generator, got {type(rng).__name__}")
