"""Read-only NumPy views of Pinocchio placement vectors (``data.oMf``, ``gdata.oMg``).

Reading one placement from Python (``data.oMf[i]``, then ``.homogeneous``)
costs several microseconds per frame, more than the kinematics that fill
them: the IK loop read four tip frames per iteration and the collision
checker about twenty geometry placements per update. The bindings' own views
of an element's rotation and translation (eigenpy returns them as arrays
over Pinocchio's memory) show where each element lives; when the elements
sit at one stride in one block (a ``std::vector`` of ``SE3``: a column-major
rotation followed by the translation) one array over that block reads every
placement at once, with the same numbers.

:func:`placement_rows` builds that array after checking, element by element,
that it addresses exactly the memory of the bindings' views; when the layout
is not the expected one it returns None and callers read the elements one by
one as before.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

__all__ = ["placement_rows"]

_DOUBLE = 8


def _address(view: np.ndarray) -> int:
    return int(view.__array_interface__["data"][0])


def placement_rows(vector: Any, count: int, owner: Any) -> np.ndarray | None:
    """A read-only ``(count, 3, 4)`` array ``[R | t]`` of the first ``count`` SE3 placements
    of ``vector`` (e.g. ``data.oMf``), reading their memory in place, or None.

    ``owner`` is the object that owns that memory (the ``pinocchio.Data`` or
    ``GeometryData``); the array keeps it alive. Entry ``[k, :, :3]`` has the
    memory layout of the bindings' ``vector[k].rotation`` (column-major),
    ``[k, :, 3]`` that of ``vector[k].translation``; the values follow every
    later in-place update of the placements. None when ``count`` is 0 or an
    element is not where one stride from the first would put it.
    """
    if count < 1:
        return None
    elements = [vector[k] for k in range(count)]
    rotations = [e.rotation for e in elements]
    translations = [e.translation for e in elements]
    base = _address(rotations[0])
    stride = _address(rotations[1]) - base if count > 1 else 12 * _DOUBLE
    if stride < 12 * _DOUBLE:
        return None
    for k in range(count):
        rot, trans = rotations[k], translations[k]
        if (
            rot.shape != (3, 3)
            or rot.strides != (_DOUBLE, 3 * _DOUBLE)
            or trans.strides != (_DOUBLE,)
        ):
            return None
        if rot.dtype != np.float64 or trans.dtype != np.float64:
            return None
        if _address(rot) != base + k * stride or _address(trans) != base + k * stride + 9 * _DOUBLE:
            return None
    block = (ctypes.c_char * (stride * (count - 1) + 12 * _DOUBLE)).from_address(base)
    block._owner = owner  # type: ignore[attr-defined]  # the memory's owner lives as long
    flat = np.frombuffer(memoryview(block), dtype=np.float64)
    rows = np.lib.stride_tricks.as_strided(
        flat, shape=(count, 3, 4), strides=(stride, _DOUBLE, 3 * _DOUBLE), writeable=False
    )
    for k in range(count):  # the same numbers as the bindings' views
        if not (
            np.array_equal(rows[k, :, :3], rotations[k])
            and np.array_equal(rows[k, :, 3], translations[k])
        ):
            return None
    return rows
