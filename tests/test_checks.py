"""The shared validators: one rule each, one message style ("<field> must be <rule>, got <value>")."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from ibe_core import checks, limits


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: checks.check_seed(-1, "sampling seed"), r"^sampling seed must be a whole number ≥ 0, got -1$"),
        (lambda: checks.check_seed(2**63, "seed"), r"^seed must be a whole number ≥ 0 below 2\^63, got 9223372036854775808$"),
        (lambda: checks.check_positive_int(0, "runs"), r"^runs must be a whole number ≥ 1, got 0$"),
        (lambda: checks.check_int(7, "state s", 0, 5), r"^state s must be a whole number in \[0, 5\], got 7$"),
        (lambda: checks.check_int(True, "k"), r"^k must be a whole number, got True$"),
        (lambda: checks.check_budget(10**400), r"^sample size must be a whole number in \[0, 10,000,000\], "
                                               r"got an integer of 401 digits$"),
        (lambda: checks.check_real("1", "slack", 0.0), r"^slack must be a finite number ≥ 0, got '1'$"),
        (lambda: checks.check_real(float("nan"), "x"), r"^x must be a finite number, got nan$"),
        (lambda: checks.check_gamma(np.float64(1.0)), r"^gamma must be a number in \[0, 1\), got 1.0$"),
        (lambda: checks.check_scalar_radius(1.5), r"^radius must be a number in \[0, 1\], got 1.5$"),
        (lambda: checks.check_probability(-0.1, "alpha"), r"^alpha must be a number in \[0, 1\], got -0.1$"),
        (lambda: checks.check_sizes(itertools.count(1), max_count=3), r"^sample sizes must hold at most 3 sizes, got more$"),
        (lambda: checks.check_sizes([]), r"^sample sizes is empty"),
        (lambda: checks.check_sizes([5, 0]), r"^sample size must be a whole number in \[1, 10,000,000\], got 0$"),
        (lambda: checks.check_choices(None, ("a", "b"), "setting", "setting"), r"^setting must be a name or a list"),
        (lambda: checks.check_choice(["a"], ("a", "b"), "prior"), r"^Unknown prior \['a'\]; allowed: a, b$"),
        (lambda: checks.check_path("", "cache_dir"), r"^cache_dir must be a directory path, got the empty string$"),
        (lambda: checks.check_callable(3, "progress"), r"^progress must be a function \(or None\), got int$"),
        (lambda: checks.check_entries((10**5, 100, 10**5), "counts"),
         r"^counts would have 100,000 x 100 x 100,000 = 1,000,000,000,000 entries \(7.28 TiB\); at most 134,217,728"),
        (lambda: checks.as_float_array("0.5", "radius"), r"^radius must be a numeric array, got text '0.5'$"),
        (lambda: checks.as_float_array([1 + 2j], "R"), r"^R\[0\] is \(1\+2j\); entries must be real"),
        (lambda: checks.as_index_array(np.array([2**64 - 1], dtype=np.uint64), "s"), r"does not fit a signed 64-bit"),
        (lambda: checks.check_values(np.array([1e201, 0.0]), 2), r"^V\[0\] is 1e\+201; entries must lie in \[-1e\+200"),
        (lambda: checks.check_counts(np.full((1, 1, 1), 2.0**54)), r"counts must be at most 2\^53"),
        (lambda: checks.check_stopping(1e-8, 10**8), r"^max_iter must be a whole number in \[1, 10,000,000\]"),
    ],
)
def test_messages(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_accepted_values_come_back_as_plain_python_numbers():
    assert checks.check_seed(np.uint64(5)) == 5 and type(checks.check_seed(np.uint64(5))) is int
    assert checks.check_real(np.float32(0.5), "x") == 0.5
    assert checks.check_sizes(range(5, 0, -1)) == (1, 2, 3, 4, 5)
    assert checks.check_choices(["b", "a", "b"], ("a", "b"), "methods", "method") == ("b", "a")
    assert checks.as_float_array(np.array([1 + 0j]), "x").dtype == np.float64  # no imaginary part: nothing lost


def test_absurd_arrays_are_refused_without_touching_memory():
    view = np.broadcast_to(np.float64(0.25), (5000, 100, 5000))  # 20 GB if it were real
    with pytest.raises(ValueError, match=r"P would have 5,000 x 100 x 5,000"):
        checks.check_kernel(view)
    assert limits.MAX_ARRAY_ENTRIES * 8 == limits.MAX_ARRAY_BYTES
