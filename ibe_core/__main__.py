"""``python -m ibe_core``: see :mod:`ibe_core.cli`."""
from __future__ import annotations

from ibe_core.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
