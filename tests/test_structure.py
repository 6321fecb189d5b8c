"""The code's shape: module and function sizes, and no import cycle between the project's modules.

These are the limits docs/ARCHITECTURE.md states (no source module over 700 lines, no function over
100 lines, the import graph a DAG). They read the source with :mod:`ast`, so they need no extras.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pdilc_gym", "baselines", "agents", "benchmarks")
MAX_MODULE_LINES = 700
MAX_FUNCTION_LINES = 100


def _sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_module_size(path: Path) -> None:
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_MODULE_LINES, f"{path.relative_to(ROOT)} has {n} lines (limit {MAX_MODULE_LINES})"


def test_function_size() -> None:
    long = []
    for path in _sources():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, "functions over the limit:\n" + "\n".join(long)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """Project modules imported by ``path`` at run time (``if TYPE_CHECKING:`` blocks excluded)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    this = _module_name(path)
    package = this if _is_package(path) else this.rpartition(".")[0]
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != this:
                found.add(name)
    return found


def test_no_import_cycle() -> None:
    paths = {_module_name(p): p for p in _sources()}
    graph = {m: _imports(p, set(paths)) for m, p in paths.items()}
    # a package importing its own submodules (re-exports) is not a cycle of concerns: drop parent -> child edges
    for m in graph:
        graph[m] = {d for d in graph[m] if not d.startswith(m + ".")}
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d] if d in stack else [m, d])
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def _raw_imports(path: Path) -> set[str]:
    """Every absolute module name ``path`` imports at run time (``pdilc_gym.baselines`` read as ``baselines``, the
    consumer folders' installed names)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for n in ast.walk(node)}
    names: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    out = set()
    for n in names:
        for pkg in ("baselines", "agents", "benchmarks"):
            if n == f"pdilc_gym.{pkg}" or n.startswith(f"pdilc_gym.{pkg}."):
                n = n[len("pdilc_gym."):]
        out.add(n)
    return out


#: The physics layer (docs/ARCHITECTURE.md): plants and the trial simulator, Q-filters, contours, laws.
PHYSICS = ("pdilc_gym.stage", "pdilc_gym._plant_forms", "pdilc_gym.qfilters", "pdilc_gym.contours", "pdilc_gym.laws")
#: What the physics must not import: the layers above it, and the RL stack.
ABOVE_PHYSICS = ("pdilc_gym.ilc", "pdilc_gym.trial", "pdilc_gym._ilc_args", "pdilc_gym.lifted", "pdilc_gym.normopt",
                 "pdilc_gym.envs", "pdilc_gym.cli", "baselines", "agents", "benchmarks", "gymnasium",
                 "stable_baselines3", "torch")


def _under(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_the_layers_import_only_below_them() -> None:
    """The physics knows nothing of the trial pipeline, the envs or Gymnasium; the envs nothing of SB3, torch or
    the consumers (the compiled kernels' codes are shared with the physics: see the layer table)."""
    bad = []
    for path in _sources():
        mod, imports = _module_name(path), _raw_imports(path)
        if _under(mod, PHYSICS):
            bad += [f"{mod} imports {n}" for n in sorted(imports) if _under(n, ABOVE_PHYSICS)]
        if _under(mod, ("pdilc_gym.envs",)):
            bad += [f"{mod} imports {n}" for n in sorted(imports)
                    if _under(n, ("baselines", "agents", "benchmarks", "stable_baselines3", "torch", "pdilc_gym.cli"))]
    assert not bad, "\n".join(bad)
