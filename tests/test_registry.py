"""The registry of estimators and pulse processors: each name defined once, looked up by name,
system and build, former spellings refused naming the new ones, the same names everywhere."""
from __future__ import annotations

import ast
from dataclasses import replace

import pytest

import lhlink
from support import ROOT
from lhlink.cli.main import main
from lhlink.errors import ChoiceError
from lhlink.estimate import registry
from lhlink.estimate.constants import LH1, LH2
from lhlink.protocol.firmware import FIRMWARE_RELEASE

NAMES = {*registry.ESTIMATORS, *registry.PULSE_PROCESSOR_NAMES, *registry.RENAMED}


def _name_literals(path) -> list[int]:
    """Lines where a registry name is written as a string in code: not a docstring, a report's
    dict key, subscript or ``.get`` key (a JSON field such as "frames", the count; a scene's
    setting such as ``firmware``, the build), a scene's list of settings, or an ``__all__``
    entry."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            skip.update(id(k) for k in node.keys if k is not None)
        elif isinstance(node, ast.Subscript):
            skip.add(id(node.slice))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "get" and node.args:
            skip.add(id(node.args[0]))
        elif isinstance(node, ast.Assign) and any(getattr(t, "id", None) in ("__all__", "SETTINGS")
                                                  for t in node.targets):
            skip.update(id(n) for n in ast.walk(node.value))
    return [(node.value, node.lineno) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and node.value in NAMES and id(node) not in skip]


def test_each_name_is_written_once_in_the_code():
    found = {}
    for path in [*(ROOT / "lhlink").rglob("*.py"), *(ROOT / "protocol").rglob("*.py")]:
        for name, line in _name_literals(path):
            found.setdefault(name, []).append(f"{path.relative_to(ROOT)}:{line}")
    assert all(len(where) == 1 for where in found.values()), found
    # every current name is written somewhere: in the registry, or as the firmware's method
    # names the crossing-beam and EKF replays take (the former ones are keys of RENAMED)
    assert set(found) == {*registry.ESTIMATORS, *registry.PULSE_PROCESSOR_NAMES}
    assert {w[0].split(":")[0] for w in found.values()} == {"lhlink/estimate/registry.py",
                                                            "protocol/firmware.py"}


def test_names_are_unique_and_no_former_spelling_is_a_current_one():
    assert len(registry.ESTIMATORS) == len({e.name for e in registry.ESTIMATORS.values()})
    assert not set(registry.RENAMED) & set(registry.ESTIMATORS)
    keys = [(p.name, s, p.build) for p in registry.PULSE_PROCESSORS for s in p.system_types]
    assert len(keys) == len(set(keys))  # a name, system and build pick one processor


def test_a_pulse_processor_is_looked_up_by_name_system_and_build():
    assert registry.pulse_processor("firmware", LH2) is registry.LH2_FIRMWARE
    assert registry.pulse_processor("firmware", LH1) is registry.LH1_FIRMWARE
    assert registry.LH2_FIRMWARE.for_system(LH1) is registry.LH1_FIRMWARE
    assert registry.pulse_processor("ideal", LH1) is registry.IDEAL is registry.IDEAL.for_system(LH2)
    with pytest.raises(ChoiceError, match=r"^pulse processor 'relaxed': LH2 only \(an LH1 deck "):
        registry.pulse_processor("relaxed", LH1)
    with pytest.raises(ChoiceError, match="one of firmware, relaxed, three-sensor, ideal"):
        registry.pulse_processor("v2", LH2)
    with pytest.raises(ChoiceError, match=r"'firmware': none for firmware 2027.01 \(for 2021, "
                                          r"2026.08\)"):
        registry.pulse_processor("firmware", LH2, build="2027.01")  # no such build


def test_firmware_2026_08_has_entries_of_its_own():
    """The current release (FIRMWARE_RELEASE) runs its own pulse processors, found by the same
    name for its build; lhlink's relaxed readings exist for the dataset's build only."""
    build = FIRMWARE_RELEASE
    assert build == "2026.08"
    assert registry.pulse_processor("firmware", LH2, build) is registry.LH2_FIRMWARE_2026
    assert registry.pulse_processor("firmware", LH1, build) is registry.LH1_FIRMWARE_2026
    assert registry.LH2_FIRMWARE_2026.for_system(LH1) is registry.LH1_FIRMWARE_2026
    assert registry.LH1_FIRMWARE_2026.for_system(LH2) is registry.LH2_FIRMWARE_2026
    assert registry.pulse_processor("ideal", LH2, build) is registry.IDEAL
    assert registry.pulse_processor("firmware", LH2) is registry.LH2_FIRMWARE  # the default build
    with pytest.raises(ChoiceError, match=r"'relaxed': none for firmware 2026.08 \(for 2021\)"):
        registry.pulse_processor("relaxed", LH2, build)
    assert registry.PULSE_PROCESSOR_NAMES == ("firmware", "relaxed", "three-sensor", "ideal")


def test_a_further_firmware_build_comes_in_as_entries(monkeypatch):
    """A build with its own pulse processor: one more entry, found for that build only."""
    v3 = replace(registry.LH2_FIRMWARE, build="2027.01", help="that build's own")
    monkeypatch.setattr(registry, "PULSE_PROCESSORS", (*registry.PULSE_PROCESSORS, v3))
    assert registry.pulse_processor("firmware", LH2, build="2027.01") is v3
    assert registry.pulse_processor("firmware", LH2) is registry.LH2_FIRMWARE
    assert registry.pulse_processor("ideal", LH2, build="2027.01") is registry.IDEAL


def test_an_estimator_is_its_entry_and_a_former_spelling_names_the_new_one():
    assert registry.estimator("frames-compensated") is registry.FRAMES_COMPENSATED
    assert registry.estimator(registry.FRAMES) is registry.FRAMES
    with pytest.raises(registry.RenamedError, match="'replay-cb' is now 'crossing-beam'"):
        registry.estimator("replay-cb")
    with pytest.raises(ChoiceError, match="'onboard': one of crossing-beam, ekf, frames"):
        registry.estimator("onboard", registry.REPLAYS)


def test_the_python_api_takes_the_same_names(tmp_path):
    assert set(lhlink.ESTIMATORS) == set(registry.ESTIMATORS)
    assert set(lhlink.REPLAYS) == set(registry.ESTIMATORS) - {"onboard"}
    with pytest.raises(ValueError, match="'replay-frames-relaxed' is now 'frames-relaxed'"):
        lhlink.analyze(tmp_path, estimator="replay-frames-relaxed")
    with pytest.raises(ValueError, match="'frames-firmware': one of crossing-beam"):
        lhlink.replay(None, tmp_path / "unread.yaml", estimator="frames-firmware")


@pytest.mark.parametrize("old", sorted(registry.RENAMED))
def test_analyze_refuses_a_former_spelling_in_one_line(tmp_path, capsys, old):
    assert main(["analyze", str(tmp_path), "--estimator", old]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"lhlink analyze: --estimator {old} is now --estimator {registry.RENAMED[old].name}"]
