"""lhlink: record Lighthouse experiments with a Crazyflie and measure how good the positioning was.

Placeholder while the public API is written.
"""
from __future__ import annotations

__version__ = "0.1.0"


def _bind_protocol_in_a_checkout() -> None:
    """Make the repository's top-level ``protocol/`` folder ``lhlink.protocol`` in a checkout.

    An install maps that folder to ``lhlink.protocol`` (see ``pyproject.toml``). When lhlink is
    imported straight from a source checkout (its root on ``sys.path``, as in a notebook
    started there), no mapping exists, so it is made here, for exactly that one name.
    """
    import importlib.util
    import sys
    from pathlib import Path

    name = f"{__name__}.protocol"
    if name in sys.modules or importlib.util.find_spec(name) is not None:
        return
    source = Path(__file__).resolve().parent.parent / "protocol" / "__init__.py"
    if source.is_file():
        spec = importlib.util.spec_from_file_location(
            name, source, submodule_search_locations=[str(source.parent)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)


_bind_protocol_in_a_checkout()
