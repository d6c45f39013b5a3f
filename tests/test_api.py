"""The Python API: the README's worked example, a package that installs as lhlink only, the shelf's
verbs, an import that changes nothing global, and the API reference."""
from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys
import sysconfig
import warnings
from importlib import metadata
from pathlib import Path

import pytest

from support import DATASET, ROOT, present
from references import ACCURACY

README = (ROOT / "README.md").read_text()


def _example(text: str) -> str:
    match = re.search(r"<!-- api-example -->\s*```python\n(.*?)```", text, re.S)
    assert match, "the README's Python API example is marked <!-- api-example -->"
    return match.group(1)


def test_the_package_docstring_shows_the_readme_example():
    import lhlink
    assert _example(README) in lhlink.__doc__


@pytest.mark.dataset
def test_the_readme_example_runs_from_a_log_to_the_accuracy(monkeypatch, capsys):
    key = "lh2_crossingBeam_flight/log01"
    if key not in present(ACCURACY):
        pytest.skip(f"the example reads {key}")
    code = _example(README)
    assert len([line for line in code.splitlines() if line.strip()]) < 15
    monkeypatch.chdir(DATASET)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    accuracy = namespace["aligned"].accuracy
    ref = ACCURACY[key]  # the published scripts' figure for this file
    assert abs(accuracy.n - ref.points) <= 0.01 * ref.points
    assert ref.mean_m - 0.002 <= accuracy.mean_m <= ref.mean_m + 5e-5
    assert f"{accuracy.mean_m * 1000:.1f} mm" in capsys.readouterr().out


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_package_installs_as_lhlink_only():
    setuptools = _pyproject()["tool"]["setuptools"]
    packages = set(setuptools["packages"])
    assert all(p == "lhlink" or p.startswith("lhlink.") for p in packages)
    # every folder of code is installed, under its name in lhlink
    mapped = {"lhlink.protocol": ROOT / "protocol"}
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "lhlink").rglob("__init__.py")}
    found |= {"lhlink." + ".".join(p.parent.relative_to(ROOT).parts)
              for p in (ROOT / "protocol").rglob("__init__.py")}
    assert found == packages
    assert setuptools["package-dir"] == {k: str(v.relative_to(ROOT)) for k, v in mapped.items()}
    # and when installed for real (not editable), nothing else lands at the top of site-packages
    site = sysconfig.get_paths()["purelib"]
    dist = next(metadata.distributions(name="lhlink", path=[site]), None)
    if dist is None:
        pytest.skip(f"lhlink is not installed in {site}")
    direct = dist.read_text("direct_url.json")
    if direct and json.loads(direct).get("dir_info", {}).get("editable"):
        return
    tops = {Path(f).parts[0] for f in dist.files if not str(f).startswith("..")}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"lhlink"}


def test_a_protocol_module_in_the_working_folder_does_not_break_lhlink(tmp_path):
    (tmp_path / "protocol.py").write_text("raise ImportError('the user\\'s own protocol.py')\n")
    (tmp_path / "protocol").mkdir()  # and a package of that name too
    (tmp_path / "protocol" / "__init__.py").write_text("VALUE = 'theirs'\n")
    result = subprocess.run([sys.executable, "-c",
                             "import lhlink, lhlink.protocol.usdlog, protocol; "
                             "print(protocol.VALUE, lhlink.decode.__name__)"],
                            cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["theirs", "decode"]


def test_lhlink_imported_from_a_checkout_has_its_protocol_shelf():
    """From the repository's root, ``lhlink`` is the checkout's, its shelf bound by lhlink itself."""
    result = subprocess.run([sys.executable, "-c",
                             "import lhlink.protocol.usdlog as u, lhlink; "
                             "assert lhlink.protocol.usdlog is u; print(lhlink.__file__)"],
                            cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()) == ROOT / "lhlink" / "__init__.py"


SHELF = ["usdlog", "usdconfig", "lighthouse_mem", "system_config", "mocap", "tum", "crtp"]


@pytest.mark.parametrize("name", SHELF)
def test_every_format_has_the_same_verbs(name):
    module = importlib.import_module(f"lhlink.protocol.{name}")
    for verb in ("load", "loads", "dump", "dumps"):
        assert callable(getattr(module, verb, None)), f"{name}.{verb}"
    assert f"lhlink.protocol.{name}" in (ROOT / "protocol" / "SPEC.md").read_text() \
        or f"`protocol.{name}`" in (ROOT / "protocol" / "SPEC.md").read_text()


def test_the_protocol_shelf_imports_nothing_else_of_lhlink():
    for path in (ROOT / "protocol").rglob("*.py"):
        text = path.read_text()
        assert not re.search(r"^\s*(from|import) lhlink\b(?!\.protocol)", text, re.M), path
        assert not re.search(r"^\s*from \.\.+(?!\w)", text, re.M) or "usdlog" in path.parts, path


def test_importing_lhlink_changes_nothing_global(tmp_path):
    code = ("import logging, matplotlib; matplotlib.use('svg'); "
            "handlers = list(logging.getLogger().handlers); "
            "import lhlink; from lhlink.analysis import figures; "
            "import numpy as np; from lhlink.analysis.folders import FolderResult; "
            "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend(); "
            "assert logging.getLogger().handlers == handlers; "
            "import sys; assert 'matplotlib.pyplot' not in sys.modules; print('ok')")
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                            text=True)
    assert result.stdout.strip() == "ok", result.stderr


def test_the_api_reference_builds_without_warnings(tmp_path):
    pdoc = pytest.importorskip("pdoc")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pdoc.pdoc("lhlink", output_directory=tmp_path)
    pages = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.html")}
    assert {"lhlink.html", "lhlink/protocol/usdlog.html", "lhlink/analysis/core/alignment.html",
            "lhlink/mock/server.html"} <= pages
    command = re.search(r"<!-- api-docs -->\s*```\n(.*?)\n```", README, re.S)
    assert command and "pdoc" in command.group(1)
