"""Numbers as the figures and pages print them: a value that rounds to zero is written without a sign.

Python keeps the sign of a negative number that rounds to zero (``f"{-0.0004:.3f}"`` is ``"-0.000"``,
``f"{-0.0:g}"`` is ``"-0"``), which reads as a real negative value on a slide.
"""
from __future__ import annotations

import re

_ZERO = re.compile(r"^[+-](?=[0.]*(?:[eE]|%|$))")


def number(value: float, spec: str = ".3f") -> str:
    """``format(value, spec)``, with the sign dropped when the printed digits are all zero.

    Examples
    --------
    >>> number(-0.0004), number(-0.0, "g"), number(-14.761, "g"), number(0.0, "+.3f")
    ('0.000', '0', '-14.761', '0.000')
    """
    return _ZERO.sub("", format(float(value), spec))


def signed(value: float, spec: str = "+.3f") -> str:
    """A difference with its sign (``"+0.120"``, ``"-0.120"``), and a rounded zero as ``"0.000"``."""
    return number(value, spec)
