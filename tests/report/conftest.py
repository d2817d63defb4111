"""A hand-built calibration result (the JSON of issue 3, item 5) for the report tests."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest


def _stats(mean: float, std: float, mx: float, lo: float, hi: float, n: int) -> dict[str, Any]:
    return {
        "n_points": n,
        "mean_mm": mean,
        "std_mm": std,
        "max_mm": mx,
        "rms_mm": math.sqrt(mean**2 + std**2),
        "axis_min_mm": {"x": lo, "y": lo * 0.8, "z": lo * 0.6},
        "axis_max_mm": {"x": hi, "y": hi * 0.8, "z": hi * 0.6},
    }


@pytest.fixture
def result_json() -> dict[str, Any]:
    history = [("pso", i, 1.2e-4 * 0.9**i) for i in range(40)]
    history += [("lm", i, 3e-9 * 0.3**i + 2.7e-10) for i in range(8)]
    params = []
    for j in range(1, 7):
        for name, unit, nominal in (
            ("theta", "rad", 0.0),
            ("d", "m", -0.1 * j),
            ("a", "m", 0.2 if j in (3, 4) else 0.0),
            ("alpha", "rad", math.pi / 2),
        ):
            ident = not (name == "theta" and j == 6) and not (name == "d" and j in (3, 4))
            delta = 1e-4 * j if unit == "m" else math.radians(0.2 * j)
            params.append(
                {
                    "name": f"{name}_{j}",
                    "group": "dh",
                    "unit": unit,
                    "nominal": nominal,
                    "identified": nominal + delta if ident else nominal,
                    "delta": delta if ident else 0.0,
                    "std": (3e-6 if unit == "m" else 2e-5) if ident else None,
                    "identifiable": ident,
                }
            )
    params[0]["name"] = "theta_1<script>alert(1)</script>"
    rng = np.random.default_rng(7)
    before = rng.normal(scale=8.0, size=(45, 3))
    after = rng.normal(scale=0.01, size=(45, 3))
    vbefore = rng.normal(scale=7.0, size=(10, 3))
    vafter = rng.normal(scale=0.01, size=(10, 3))
    return {
        "method": "pso-lm",
        "status": "converged",
        "message": "LM converged (ftol)",
        "robot": "space-manipulator",
        "iterations": 48,
        "cost_unit": "m^2",
        "statistics": {
            "train": {
                "before": _stats(11.2345, 4.1234, 18.8765, -15.1, 14.2, 45),
                "after": _stats(0.0161, 0.0072, 0.0334, -0.021, 0.024, 45),
            },
            "validation": {
                "before": _stats(10.5432, 2.9876, 15.0432, -12.3, 11.9, 10),
                "after": _stats(0.0173, 0.0061, 0.0287, -0.019, 0.018, 10),
            },
        },
        "parameters": params,
        "identifiability": {
            "rank": 19,
            "n_parameters": 24,
            "condition_number": 812.5,
            "o1": 0.0123,
            "unidentifiable": ["theta_6", "d_3", "d_4", "a_6", "alpha_6"],
            "combinations": ["d_2 - d_3 + d_4"],
        },
        "outliers": [False] * 44 + [True],
        "history": history,
        "residuals": {
            "train": {"before_mm": before.tolist(), "after_mm": after.tolist()},
            "validation": {"before_mm": vbefore.tolist(), "after_mm": vafter.tolist()},
        },
        "timing": {"total_s": 0.0421},
    }
