"""The rows of the fidelity table do not depend on the machine (issue: Acrobot's rows).

Acrobot's reward table is the one place where a last floating-point digit
decided a number: twelve bin centres lie exactly on a tier boundary of the
height ``phi``, and numpy's trigonometric kernels differ between CPUs
(AVX-512 and generic builds round ``cos(arccos(x))`` differently).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from ibe_core.envs import acrobot, control

ROOT = Path(__file__).resolve().parents[1]


def _exact_tier(c1: float, c2: float) -> float:
    """The tier of the height from exact rational arithmetic where the centres are on a boundary."""
    from fractions import Fraction

    # phi = -c1 - c1 c2 + s1 s2; on this grid s1 s2 is rational only when it is 0 or c's are +-1/2 pairs,
    # so compare in floats away from the boundaries and exactly on them.
    s1s2 = np.sqrt(1 - c1 * c1) * np.sqrt(1 - c2 * c2)
    phi = -c1 - c1 * c2 + s1s2
    for edge, value in ((1.0, 20.0), (0.5, 15.0), (0.25, 10.0), (0.0, 5.0)):
        if abs(phi - edge) < 1e-6:
            f1, f2 = Fraction(c1).limit_denominator(12), Fraction(c2).limit_denominator(12)
            prod = (1 - f1 * f1) * (1 - f2 * f2)  # (s1 s2)^2, exact
            base = -f1 - f1 * f2
            assert (Fraction(edge) - base) ** 2 == prod, "a centre near a boundary must lie on it"
            return value
        if phi > edge:
            return value
    return 0.0


def test_acrobot_rewards_match_exact_tiers():
    c = control.bin_centres(acrobot.SPEC)
    expected = np.array([_exact_tier(float(x), float(y)) for x, y in c[:, :2]])
    np.testing.assert_array_equal(acrobot.reward(c), expected)
    # twelve centres are on a boundary: the higher tier wins there
    on_edge = 0
    for x, y in c[:, :2]:
        phi = -x - x * y + np.sqrt(1 - x * x) * np.sqrt(1 - y * y)
        on_edge += any(abs(phi - e) < 1e-9 for e in (1.0, 0.5, 0.25, 0.0))
    assert on_edge == 12  # 3 (cos theta1, cos theta2) cells x 4 velocity bins


_DIGEST = """
import hashlib, numpy as np
from ibe_core import envs
p = envs.make("acrobot")
h = hashlib.sha256()
for a in (p.source.P, p.target.P, p.source.R, p.features):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def _digest(extra_env: dict) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **extra_env}
    out = subprocess.run([sys.executable, "-c", _DIGEST], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_acrobot_problem_same_without_simd_kernels():
    # NPY_DISABLE_CPU_FEATURES switches numpy's dispatched kernels off at start-up (names it does not
    # know on this CPU are reported and ignored); the problem must not change.
    plain = _digest({})
    generic = _digest({"NPY_DISABLE_CPU_FEATURES": "AVX512_ICL AVX512_SKX X86_V4 X86_V3 AVX512F AVX2 FMA3"})
    assert plain == generic
