"""The layering of the package: core → engine → systems → CLI, no way back, no circles."""

import ast
from pathlib import Path

import hypermpc

ROOT = Path(hypermpc.__file__).parent
ENGINE = "hypermpc.experiment"
SYSTEMS = "hypermpc.systems"
EDGE = "hypermpc.cli"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Every hypermpc module -> the hypermpc modules it imports (anywhere in the file)."""
    modules = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module)
                found |= {f"{node.module}.{a.name}" for a in node.names}
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def _layer(module: str) -> int:
    for rank, prefix in enumerate((EDGE, SYSTEMS, ENGINE)):
        if module == prefix or module.startswith(prefix + "."):
            return 3 - rank
    return 0  # the core


def test_no_module_imports_a_higher_layer():
    upward = sorted((m, d) for m, deps in _imports().items() for d in deps
                    if _layer(d) > _layer(m))
    assert not upward, f"imports from a lower into a higher layer: {upward}"


def test_there_is_no_import_circle():
    graph = _imports()
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node, path):
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycle.extend(path[path.index(dep):] + [dep] if dep in path else [node, dep])
                return True
            if dep not in state and visit(dep, path + [dep]):
                return True
        state[node] = 2
        return False

    for node in sorted(graph):
        if node not in state and visit(node, [node]):
            break
    assert not cycle, " -> ".join(cycle)


def test_only_the_systems_name_a_system():
    # the built-in *models* (hypermpc.models) are named like their systems; the code of the
    # core, the engine and the CLI never spells a system's name
    names = [p.name for p in (ROOT / "systems").iterdir() if (p / "system.py").exists()]
    offenders = []
    for path in ROOT.rglob("*.py"):
        module = _module_name(path)
        if _layer(module) == 2 or module.startswith("hypermpc.models"):
            continue
        code = [n.value for n in ast.walk(ast.parse(path.read_text()))
                if isinstance(n, ast.Constant) and isinstance(n.value, str)]
        offenders += [f"{module}: {n}" for n in names for c in code if c == n]
    assert names and not offenders, offenders


def test_source_files_stay_small():
    big = {str(p.relative_to(ROOT)): n for p in ROOT.rglob("*.py")
           if (n := len(p.read_text().splitlines())) > 450}
    assert not big, f"files over 450 lines: {big}"
