"""The package's layers (docs/code.md): every module imports only modules of its own layer or
of the layers below, and no modules import each other in a loop, imports inside functions
and type-only imports included."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "suspsim"


def layers() -> dict[str, int]:
    """Module or package prefix -> layer number, from the table of docs/code.md (bottom
    first)."""
    text = (ROOT / "docs" / "code.md").read_text()
    table = text.split("## Layers, bottom to top", 1)[1].split("\n## ", 1)[0]
    out = {}
    rows = [r for r in table.splitlines() if r.startswith("| ") and "---" not in r][1:]
    for level, row in enumerate(rows):
        for name in re.findall(r"`([^`]+)`", row.split("|")[2]):
            out[name.removesuffix(".py").rstrip("/").replace("/", ".")] = level
    return out


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports(path: Path) -> set[str]:
    """The suspsim modules a file imports (relative to the package), anywhere in it."""
    here = module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("suspsim")]
            out |= {n.removeprefix("suspsim").lstrip(".") for n in names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            elif node.module and node.module.startswith("suspsim"):
                target = node.module.removeprefix("suspsim").lstrip(".")
            else:
                continue
            # `from . import x` names a module x of that package, or a name in it
            for alias in node.names:
                sub = f"{target}.{alias.name}" if target else alias.name
                out.add(sub if (PACKAGE / sub.replace(".", "/")).with_suffix(".py").exists()
                        or (PACKAGE / sub.replace(".", "/")).is_dir() else target)
    return {m for m in out if m}


def layer_of(module: str, table: dict[str, int]) -> int:
    for prefix in sorted(table, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return table[prefix]
    raise AssertionError(f"{module} is in no layer of docs/code.md")


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports(p) for p in PACKAGE.rglob("*.py")}


def test_every_module_has_a_layer_and_imports_only_downwards():
    table = layers()
    wrong = []
    for module, targets in graph().items():
        if not module:
            continue
        mine = layer_of(module, table)
        wrong += [f"{module} (layer {mine}) imports {t} (layer {layer_of(t, table)})"
                  for t in targets if layer_of(t, table) > mine]
    assert not wrong, wrong


def test_no_import_cycle():
    edges = graph()
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(m, path):
        state[m] = 1
        for t in edges.get(m, ()):
            if t == m or t not in edges:
                continue
            assert state.get(t) != 1, " -> ".join([*path, m, t])
            if t not in state:
                visit(t, [*path, m])
        state[m] = 2

    for m in edges:
        if m not in state:
            visit(m, [])
