"""The packages import downwards only: each may import the layers below it, never one above,
so there are no cycles (and the pure core stays free of adapters)."""

import ast
from pathlib import Path

import lumenforce

ROOT = Path(lumenforce.__file__).parent
# lowest first; a module may import from its own layer's package and from lower layers
LAYERS = ("errors", "core", "bounds", "values", "clock", "workers", "io", "devices", "sim",
          "analysis", "service", "batch", "bench", "cli")
TOP_LEVEL = {"__init__", "__main__"}


def _imports(path: Path, root: Path = ROOT) -> set[str]:
    """The lumenforce packages (first name below lumenforce, at root) one module imports."""
    parts = path.relative_to(root).parts[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(parts)[: len(parts) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.startswith("lumenforce."):
                name = node.module.removeprefix("lumenforce.")
            else:
                continue
        elif isinstance(node, ast.Import):
            names = [a.name.removeprefix("lumenforce.") for a in node.names
                     if a.name.startswith("lumenforce.")]
            if not names:
                continue
            name = names[0]
        else:
            continue
        if name:
            out.add(name.split(".")[0])
    return out


def test_every_package_imports_only_the_layers_below_it():
    upward = []
    for path in sorted(ROOT.rglob("*.py")):
        package = path.relative_to(ROOT).parts[0].removesuffix(".py")
        if package in TOP_LEVEL:
            continue
        assert package in LAYERS, f"{package}: not placed in LAYERS"
        level = LAYERS.index(package)
        for target in _imports(path) - {package}:
            if target in TOP_LEVEL:
                continue
            assert target in LAYERS, f"{path}: imports unknown package {target}"
            if LAYERS.index(target) > level:
                upward.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_the_check_sees_an_upward_import(tmp_path):
    """The parser resolves relative imports: `from ..service import x` inside core is seen."""
    root = tmp_path / "lumenforce"
    (root / "core" / "fem").mkdir(parents=True)
    probe = root / "core" / "fem" / "probe.py"
    probe.write_text("from ...service.config import RigConfig\nfrom . import mesh\n"
                     "import numpy\nimport lumenforce.sim.render\n")
    assert _imports(probe, root) == {"service", "core", "sim"}
