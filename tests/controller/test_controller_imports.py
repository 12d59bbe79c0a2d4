"""The controller never sees the plant's model: no module under controller/ imports uvms.sim."""

import ast
from pathlib import Path

CONTROLLER = Path(__file__).resolve().parents[2] / "controller"


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:  # relative: controller/ is uvms.controller, so ".." is uvms
                base = ["uvms", "controller"][: max(0, 2 - (node.level - 1))]
                mod = ".".join(base + ([mod] if mod else []))
            yield mod
            for a in node.names:
                yield f"{mod}.{a.name}" if mod else a.name


def test_controller_sources_exist():
    assert list(CONTROLLER.rglob("*.py")), "no controller sources found"


def test_no_controller_module_imports_the_plant():
    offenders = []
    for path in CONTROLLER.rglob("*.py"):
        for name in _imports(path):
            if name == "uvms.sim" or name.startswith("uvms.sim.") or name == "sim" or name.startswith("sim."):
                offenders.append(f"{path.relative_to(CONTROLLER.parent)}: {name}")
    assert not offenders, offenders
