"""The default PSO search box of a calibration problem (delta coordinates, SI): nominal
half-widths per parameter group and unit, widened by what a selected parameter absorbs of the
parameters held at nominal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .error_model import ParameterSpec
from .identifiability import Identifiability

Array = NDArray[np.float64]

#: Default PSO box half-widths (delta coordinates, SI) per group and unit.
BOX_HALF_WIDTH: dict[tuple[str, str], float] = {
    ("dh", "m"): 2e-3,
    ("dh", "rad"): math.radians(1.0),
    ("joint", "m"): 2e-3,
    ("joint", "rad"): math.radians(1.0),
    ("registration", "m"): 20e-3,
    ("registration", "rad"): math.radians(2.0),
    ("marker", "m"): 5e-3,
    ("marker", "rad"): math.radians(2.0),  # around the guess from the measured orientations
}


def box_half_widths(
    parameters: Sequence[ParameterSpec], info: Identifiability, *, held: NDArray[np.bool_]
) -> Array:
    """(P,) PSO box half-widths, SI (the unit of each parameter).

    ``half_p`` from :data:`BOX_HALF_WIDTH`, widened for each selected parameter s by what it
    absorbs of the ``held`` ones (P,) bool (parameters held at nominal although they act on the
    points): ``half_s + Σ_u |c_su| · half_u`` with ``c_su`` from :attr:`Identifiability.absorption`.
    A held parameter u has a true deviation within ±half_u, and s then estimates ``s + Σ c_su u``
    (to first order), so this is the smallest box (per coordinate) that contains every such
    effective truth. Without held parameters the nominal half-widths are returned unchanged.
    """
    half = np.array([BOX_HALF_WIDTH[(p.group, p.unit)] for p in parameters])
    index = {p.name: i for i, p in enumerate(parameters)}
    sel = np.array([index[n] for n in info.selected], dtype=np.int64)
    uni = np.array([index[n] for n in info.unidentifiable], dtype=np.int64)
    if sel.size == 0 or uni.size == 0:
        return half
    keep = np.asarray(held, dtype=bool)[uni]
    if not keep.any():
        return half
    C = info.absorption_matrix()[:, keep]
    half[sel] = half[sel] + np.abs(C) @ half[uni[keep]]
    return half
