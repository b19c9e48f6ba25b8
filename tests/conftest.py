"""Shared pytest configuration.

Hypothesis runs derandomised by default, so a CI run is reproducible: the same
code always meets the same examples.  Set ``HYPOTHESIS_PROFILE=explore`` to
draw fresh random examples locally (failures are then saved in ``.hypothesis``).
"""
from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("repeatable", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))
