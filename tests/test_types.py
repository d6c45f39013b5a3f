"""The typed layers (``[tool.mypy]`` in pyproject.toml: the protocol, the estimators, the
analysis core) pass mypy."""
from __future__ import annotations

import subprocess
import sys

import pytest

from support import ROOT


def test_the_typed_layers_pass_mypy(tmp_path):
    pytest.importorskip("mypy", reason="mypy is in the test extras: pip install '.[test]'")
    result = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path)], cwd=ROOT,
                            capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-4000:]
