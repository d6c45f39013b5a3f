"""The committed fixtures are exactly what fixtures/generate.py makes."""
import runpy

from support import FIXTURES


def test_fixtures_are_reproducible():
    generators = runpy.run_path(str(FIXTURES / "generate.py"), run_name="fixtures")["FIXTURES"]
    for name, make in generators.items():
        assert (FIXTURES / name).read_bytes() == make(), f"regenerate fixtures/{name}"
