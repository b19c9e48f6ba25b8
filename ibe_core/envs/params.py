"""Validation of the shift parameters shared by every environment.

Each check raises ``ValueError`` naming the parameter, the bad value and
what is allowed; :func:`ibe_core.checks.check_gamma` handles the discount.
"""
from __future__ import annotations

import math
import numbers

from ibe_core.checks import check_gamma


def check_unit_interval(value, name: str) -> float:
    """A real number in [0, 1] (``r_s``, ``r_t``, ``alpha``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number in [0, 1], got {value!r}")
    value = float(value)
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"{name} = {value}; it must lie in [0, 1]")
    return value


def check_seed(seed) -> int:
    """An integer >= 0 (bools are rejected)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed = {seed}; it must be an integer >= 0")
    return int(seed)


def check_reward_value(value, name: str) -> float:
    """A finite real number (a reward parameter such as ``goal_reward``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return float(value)


def check_shift(r_s, r_t, alpha, gamma) -> tuple[float, float, float, float]:
    """Validate the four shift parameters of Tables 3 and 4.

    Returns
    -------
    (r_s, r_t, alpha, gamma) as floats
    """
    return (
        check_unit_interval(r_s, "r_s"),
        check_unit_interval(r_t, "r_t"),
        check_unit_interval(alpha, "alpha"),
        check_gamma(gamma),
    )
