"""Where the tests find a clone of ``bitcraze/crazyflie-lib-python``: ``$CFLIB_REPO``.

The clone is not part of the project (docs/testing.md says how to get one); tests that run its
scripts skip without it.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

CFLIB_REPO = Path(os.environ["CFLIB_REPO"]) if os.environ.get("CFLIB_REPO") else None
needs_cflib_clone = pytest.mark.skipif(
    CFLIB_REPO is None or not (CFLIB_REPO / "examples").is_dir(),
    reason="needs a clone of bitcraze/crazyflie-lib-python in $CFLIB_REPO (see docs/testing.md)")
