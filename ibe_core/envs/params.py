"""Validation of the shift parameters shared by every environment.

Each check raises ``ValueError`` naming the parameter, the bad value and
what is allowed; :func:`ibe_core.checks.check_gamma` handles the discount.
"""
from __future__ import annotations

from ibe_core import checks
from ibe_core.checks import check_gamma, check_probability, check_real
from ibe_core.limits import MAX_MAGNITUDE


def check_unit_interval(value, name: str) -> float:
    """A real number in [0, 1] (``r_s``, ``r_t``, ``alpha``)."""
    return check_probability(value, name)


def check_seed(seed) -> int:
    """A seed: a whole number in [0, 2^63 - 1] (bools are rejected)."""
    return checks.check_seed(seed, "seed")


def check_reward_value(value, name: str) -> float:
    """A finite reward parameter such as ``goal_reward``, within ``±limits.MAX_MAGNITUDE``."""
    return check_real(value, name, -MAX_MAGNITUDE, MAX_MAGNITUDE)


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
