"""The house by concept: folders in one direction, no import cycle, no plotting on import.

Every ``import`` and ``from ... import`` statement in ``fxt_jax`` counts, those inside
function bodies included, so a cycle cannot hide in a function-local import.
"""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "fxt_jax"
# lower first: a module may import from its own folder and from folders before it
LAYERS = (
    "errors",
    "io",
    "model",
    "plants",
    "params",
    "sim",
    "analysis",
    "search",
    "report",
    "export",
    "cli",
)


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(path: pathlib.Path) -> set:
    """Every fxt_jax module ``path`` imports (``from pkg import name`` counts as pkg.name when
    that is a module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("fxt_jax")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fxt_jax"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in MODULES else node.module)
    return found


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
GRAPH = {name: _imported(path) - {name} for name, path in MODULES.items()}


def _folder(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_module_lives_in_a_layer_folder():
    top_level = {m for m in MODULES if m.count(".") == 1 and MODULES[m].name != "__init__.py"}
    assert top_level == {"fxt_jax.errors"}, top_level
    assert {_folder(m) for m in MODULES if m != "fxt_jax"} == set(LAYERS)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "fxt_jax"))
def test_no_folder_imports_a_higher_one(module):
    rank = LAYERS.index(_folder(module))
    higher = [t for t in GRAPH[module] if t != "fxt_jax" and LAYERS.index(_folder(t)) > rank]
    assert not higher, f"{module} imports {higher} from a higher folder"


def test_the_import_graph_has_no_cycle():
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for t in sorted(GRAPH.get(m, ())):
            if t not in GRAPH:
                continue
            if state.get(t) == "open":
                cycle = stack[stack.index(t) :] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = "done"

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_the_library_never_imports_tuning_or_the_cli():
    for name, targets in GRAPH.items():
        if _folder(name) != "cli":
            assert not any(t.startswith("fxt_jax.cli") for t in targets), name
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            mods = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            assert not any(m == "tuning" or m.startswith("tuning.") for m in mods), path


def test_tuning_never_imports_the_cli_but_in_its_command():
    for path in (ROOT / "tuning").glob("*.py"):
        if path.name.startswith("command"):  # command*.py: the CLI layer of tuning
            continue
        assert not any(t.startswith("fxt_jax.cli") for t in _imported(path)), path


def test_importing_the_library_imports_no_plotting_library():
    code = (
        "import sys, fxt_jax; print(sorted(m for m in sys.modules if m.startswith('matplotlib')))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
