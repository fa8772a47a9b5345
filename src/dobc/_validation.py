"""Checks at the API's edge: shapes, finiteness, positivity, with messages that name things."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .errors import DimensionError, InvalidParameterError


def vector(value: object, size: int, name: str) -> np.ndarray:
    """``value`` as a finite float64 vector of length ``size``, or a clear error."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"{name} must be an array of {size} numbers, got {value!r}"
        ) from exc
    if arr.ndim != 1 or arr.shape[0] != size:
        raise DimensionError(f"{name} must have size {size}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite, got {arr}")
    return arr


def gain(value: object, size: int, name: str, *, strictly_positive: bool = True) -> np.ndarray:
    """A scalar or per-joint gain as a vector of ``size``; positive (or non-negative)."""
    arr = per_joint(value, size, name)
    if strictly_positive and not np.all(arr > 0):
        raise InvalidParameterError(f"{name} must be > 0, got {arr}")
    if not strictly_positive and not np.all(arr >= 0):
        raise InvalidParameterError(f"{name} must be >= 0, got {arr}")
    return arr


def per_joint(value: object, size: int, name: str) -> np.ndarray:
    """A scalar or per-joint vector of any finite values, as a vector of ``size``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"{name} must be a number or {size} numbers, got {value!r}"
        ) from exc
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    elif arr.ndim != 1 or arr.shape[0] != size:
        raise DimensionError(
            f"{name} must be a scalar or have size {size} (one per joint), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite, got {arr}")
    return arr


def positive_scalar(value: object, name: str, *, allow_zero: bool = False) -> float:
    """A finite positive float, or a clear error naming ``name``."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{name} must be finite and {bound}, got {value!r}")
    return x


def names(values: Iterable[str], known: Iterable[str], what: str) -> list[str]:
    """Check each name is known; raise UnknownNameError listing the known ones."""
    from .errors import UnknownNameError

    known_list = list(known)
    out = []
    for v in values:
        if v not in known_list:
            raise UnknownNameError(f"unknown {what} {v!r}; known: {', '.join(known_list)}")
        out.append(v)
    return out
