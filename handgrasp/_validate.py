"""Input validation at the API boundary: coerce once, check once, raise clearly."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from handgrasp.exceptions import (
    InvalidArgumentError,
    InvalidFrictionError,
    NonFiniteInputError,
    ShapeError,
)


def as_array(
    name: str, value: npt.ArrayLike, shape: tuple[int | None, ...], expected: str
) -> np.ndarray:
    """Return ``value`` as a float array of the given shape (``None`` = any length).

    Raises:
        ShapeError: the array does not have that shape or is not numeric.
        NonFiniteInputError: the array holds NaN or infinity.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(name, (), expected + f" of numbers ({exc})") from None
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        raise ShapeError(name, tuple(arr.shape), expected)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteInputError(name, f"{arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return arr


def as_points(name: str, value: npt.ArrayLike, count: int | None = None) -> np.ndarray:
    """Coerce ``value`` to an ``(n, 3)`` float array (exactly ``count`` rows if given)."""
    what = f"({count}, 3)" if count is not None else "(n, 3)"
    return as_array(name, value, (count, 3), what)


def as_unit_vectors(name: str, value: npt.ArrayLike, count: int | None = None) -> np.ndarray:
    """Coerce to ``(n, 3)`` and normalise each row; a zero row is an error."""
    arr = as_points(name, value, count)
    norms = np.linalg.norm(arr, axis=1)
    if np.any(norms < 1e-12):
        i = int(np.argmin(norms))
        raise InvalidArgumentError(f"{name}[{i}]", arr[i].tolist(), "normals must be non-zero")
    return arr / norms[:, None]


def as_mu(mu: Any) -> float:
    """Validate a Coulomb friction coefficient: a positive finite number."""
    if isinstance(mu, bool):
        raise InvalidFrictionError(mu)
    try:
        value = float(mu)
    except (TypeError, ValueError):
        raise InvalidFrictionError(mu) from None
    if not math.isfinite(value) or value <= 0.0:
        raise InvalidFrictionError(mu)
    return value


def as_positive(name: str, value: Any) -> float:
    """Validate a positive finite scalar (scale factors, tolerances)."""
    if isinstance(value, bool):
        raise InvalidArgumentError(name, value, f"{name} must be a positive finite number")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(
            name, value, f"{name} must be a positive finite number"
        ) from None
    if not math.isfinite(out) or out <= 0.0:
        raise InvalidArgumentError(name, value, f"{name} must be a positive finite number")
    return out


def readonly(arr: np.ndarray) -> np.ndarray:
    """Mark an array read-only (values held by frozen dataclasses)."""
    arr.setflags(write=False)
    return arr
