"""Frozen arrays: the read-only, C-contiguous views the core's frozen dataclasses hold."""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

_T = TypeVar("_T", bound=np.generic)


def read_only(a: NDArray[_T]) -> NDArray[_T]:
    """A C-contiguous, read-only view (or copy) of ``a``. A view shares ``a``'s data: pass
    arrays nobody writes to afterwards (a fresh result, or a copy)."""
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a
