"""The package's layers import one way: common <- sim <- datasets <- eval <- report <- repro <- cli,
and no module imports another that imports it back, even lazily inside a function. Read from the
source (ast), so a new import that breaks the layering fails here, not in a user's session."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "mtsafe_bench"
LAYERS = ("common", "sim", "datasets", "eval", "report", "repro")  # bottom to top
TOP = len(LAYERS)  # the CLI


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:  # the package itself registers the tasks: the simulator's level
        return LAYERS.index("sim")
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else TOP


def imports(path: Path) -> set[str]:
    """Every module of the package or of the agents that `path` imports, anywhere in the file."""
    modules = {module_name(p) for p in PACKAGE.rglob("*.py")}
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            submodules = {f"{node.module}.{alias.name}" for alias in node.names} & modules
            # `from package import submodule` imports the submodule; anything else, the module itself
            found |= submodules if len(submodules) == len(node.names) else {node.module, *submodules}
    found.discard(module_name(path))
    return {m for m in found if m in modules or m.split(".")[0] in ("agents", "mtsafe_agents")}


GRAPH = {module_name(p): imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_no_module_imports_a_layer_above_its_own(module):
    upward = sorted(m for m in GRAPH[module] if m.split(".")[0] != "mtsafe_bench" or layer(m) > layer(module))
    assert not upward, f"{module} (layer {layer(module)}) imports {upward}"


def test_there_is_no_import_cycle():
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for other in sorted(GRAPH.get(module, ())):
            if other not in GRAPH:
                continue
            if state.get(other) == 1:
                cycle = path[path.index(other):] + [other] if other in path else [module, other]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if other not in state:
                visit(other, [*path, other])
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])


def test_every_package_is_shipped():
    """pyproject lists the packages (the agents folder ships as `mtsafe_agents`): a new sub-package
    missing from the list would be absent from an installed wheel."""
    import tomllib

    config = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {"mtsafe_agents": PACKAGE.parent / "agents", "mtsafe_bench": PACKAGE}
    found = set()
    for name, folder in folders.items():
        found |= {".".join([name, *p.parent.relative_to(folder).parts]) for p in folder.rglob("__init__.py")}
    assert set(config["packages"]) == found
    assert config["package-dir"] == {"mtsafe_agents": "agents"}
