"""The layers' imports point one way, as docs/architecture.md draws them.

Each module's imports (``import`` and ``from`` statements anywhere in it, function-level
ones included) are read with ``ast`` and mapped to layers; a layer may import only those
below it in ``ALLOWED``.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

ALLOWED = {
    "protocol": set(),  # pure codecs: nothing of lhlink
    "errors": {"protocol"},
    "estimate": {"protocol", "errors"},
    "analysis": {"protocol", "errors", "estimate"},
    "device": {"protocol", "errors"},  # cflib's side: no mock, no estimator
    "radio": {"protocol", "errors"},  # reaches the mock through packets only
    "mock": {"protocol", "errors", "estimate", "radio"},
    "api": {"protocol", "errors", "estimate", "analysis", "device", "mock", "radio"},
    "cli": {"protocol", "errors", "estimate", "analysis", "device", "mock", "radio", "api"},
}


def layer(module: str) -> str | None:
    """The layer of a dotted module name of ours, None for anything else."""
    parts = module.split(".")
    if parts[0] == "protocol" or parts[:2] == ["lhlink", "protocol"]:
        return "protocol"
    if parts[0] != "lhlink":
        return None
    return "api" if len(parts) == 1 else parts[1]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, root: Path) -> set[str]:
    """Every module ``path`` imports, relative imports resolved."""
    name = module_name(path, root)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                found.add(".".join(base + ([node.module] if node.module else [])))
            else:
                found.add(node.module)
    return found


def violations(root: Path) -> list[str]:
    """``file: layer -> layer (module)`` for every import the table forbids."""
    bad = []
    for path in sorted([*root.glob("lhlink/**/*.py"), *root.glob("protocol/**/*.py")]):
        source = layer(module_name(path, root))
        for target in sorted(imports(path, root)):
            to = layer(target)
            if to and to != source and to not in ALLOWED[source]:
                bad.append(f"{path.relative_to(root)}: {source} -> {to} ({target})")
    return bad


def test_every_import_points_down_the_layers():
    assert violations(ROOT) == []


def test_every_module_is_in_a_layer_the_table_knows():
    layers = {layer(module_name(p, ROOT)) for p in ROOT.glob("lhlink/**/*.py")}
    assert layers <= set(ALLOWED), layers - set(ALLOWED)


def test_a_forbidden_import_is_found(tmp_path):
    """The check can fail: estimators importing the mock, the protocol importing lhlink, in a
    function body, and a relative import climbing into the device layer."""
    for folder in ("lhlink/estimate", "lhlink/device", "lhlink/mock", "protocol"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "__init__.py").write_text("")
    (tmp_path / "lhlink/__init__.py").write_text("")
    (tmp_path / "lhlink/estimate/fine.py").write_text("from lhlink.protocol import crtp\nfrom . import x\n")
    (tmp_path / "lhlink/estimate/bad.py").write_text("def f():\n    from ..mock import server\n")
    (tmp_path / "protocol/bad.py").write_text("import lhlink.errors\n")
    (tmp_path / "lhlink/mock/bad.py").write_text("from ..device.link import connect\n")
    assert violations(tmp_path) == [
        "lhlink/estimate/bad.py: estimate -> mock (lhlink.mock)",
        "lhlink/mock/bad.py: mock -> device (lhlink.device.link)",
        "protocol/bad.py: protocol -> errors (lhlink.errors)",
    ]
