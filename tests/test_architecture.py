"""The package's layering: settings and seeds at the bottom, no import cycle anywhere."""

from __future__ import annotations

import ast
import itertools
import subprocess
import sys
from pathlib import Path

import jacquard

PACKAGE = Path(jacquard.__file__).parent
HEAVY = ("mujoco", "bpy", "cv2", "trimesh", "coacd", "scipy", "OpenImageIO", "ray", "rich", "typer")


def test_config_and_seeds_import_no_heavy_packages():
    code = ("import sys, jacquard.seeds, jacquard.config.generate; "  # generate imports every stage's
            f"print(','.join(m for m in {(*HEAVY, 'numpy')!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"jacquard.config / jacquard.seeds import {out.stdout.strip()}"
    # The check itself can fail: a module that imports OpenCV is seen.
    code = "import sys, jacquard.render.stereo; print('cv2' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def package_modules(package: Path = PACKAGE) -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its own name, for its ``__init__``)."""
    out = {}
    for path in package.rglob("*.py"):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> dict[str, int]:
    """The package's modules that ``name`` imports (module level and inside functions, not under
    ``if TYPE_CHECKING:``), each with the line of its first import."""
    is_package = path.name == "__init__.py"
    found: dict[str, int] = {}

    def resolve(dotted: str) -> str | None:
        while dotted and dotted not in modules:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    def add(target: str | None, line: int) -> None:
        if target is None or target == name:
            return
        found.setdefault(target, line)
        # Importing jacquard.a.b from outside jacquard.a runs jacquard/a/__init__.py first.
        package = target.rpartition(".")[0]
        while package != "jacquard" and not (name == package or name.startswith(package + ".")):
            found.setdefault(package, line)
            package = package.rpartition(".")[0]

    class Visitor(ast.NodeVisitor):
        def visit_If(self, node: ast.If) -> None:
            if _is_type_checking(node.test):
                for child in node.orelse:
                    self.visit(child)
            else:
                self.generic_visit(node)

        def visit_Import(self, node: ast.Import) -> None:
            for alias in node.names:
                if alias.name.split(".")[0] == "jacquard":
                    add(resolve(alias.name), node.lineno)

        def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            if module.split(".")[0] != "jacquard":
                return
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                add(sub if sub in modules else resolve(module), node.lineno)

    Visitor().visit(ast.parse(path.read_text(encoding="utf-8")))
    return found


def import_graph(package: Path = PACKAGE) -> dict[str, dict[str, int]]:
    modules = package_modules(package)
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def find_cycle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle of the graph (its modules in import order, the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(graph.get(node, {})):
            if state.get(target) == 1:
                return [*path[path.index(target):], target]
            if target not in state and (cycle := visit(target)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_cycle_finder_sees_function_level_imports(tmp_path):
    pkg = tmp_path / "jacquard"
    (pkg / "low").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "low" / "__init__.py").write_text("")
    (pkg / "low" / "a.py").write_text("def f():\n    from jacquard.top import g\n")
    (pkg / "top.py").write_text("from jacquard.low import a\nif TYPE_CHECKING:\n    import jacquard.x\n")
    graph = import_graph(pkg)
    assert graph["jacquard.top"] == {"jacquard.low.a": 1, "jacquard.low": 1}
    assert find_cycle(graph) == ["jacquard.low.a", "jacquard.top", "jacquard.low.a"]
    (pkg / "low" / "a.py").write_text("")
    assert find_cycle(import_graph(pkg)) is None
    # A package's __init__ importing a module that imports the package's submodule is a cycle too.
    (pkg / "low" / "__init__.py").write_text("import jacquard.top\n")
    assert find_cycle(import_graph(pkg)) == ["jacquard.low", "jacquard.top", "jacquard.low"]


def test_package_import_graph_is_acyclic():
    graph = import_graph()
    assert len(graph) > 50 and graph["jacquard.cli"]  # the walk found the package and its imports
    cycle = find_cycle(graph)
    if cycle:
        steps = [f"{a} imports {b} (line {graph[a][b]})" for a, b in itertools.pairwise(cycle)]
        raise AssertionError("import cycle:\n  " + "\n  ".join(steps))


# --- the package's top-level units and their layers --------------------------------------------------

ARCHITECTURE = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


def unit_of(module: str) -> str | None:
    """The top-level unit of a module (``jacquard.sgt.judge`` → ``sgt``); None for the package's own
    ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def unit_graph(graph: dict[str, dict[str, int]]) -> dict[str, dict[str, str]]:
    """Unit → the units it imports, each with one module-level import that does it (``a imports b:line``)."""
    out: dict[str, dict[str, str]] = {}
    for module, targets in graph.items():
        a = unit_of(module)
        if a is None:
            continue
        out.setdefault(a, {})
        for target, line in targets.items():
            b = unit_of(target)
            if b is not None and b != a:
                out[a].setdefault(b, f"{module} imports {target} (line {line})")
    return out


def documented_layers(text: str) -> list[list[str]]:
    """The layers listed under ``## Layers``, top first: each line of its first code block names its
    units before any parenthesised comment, comma-separated."""
    section = text.split("\n## Layers", 1)[1]
    block = section.split("```", 2)[1]
    layers = []
    for line in block.splitlines():
        names = [n.strip() for n in line.split("(", 1)[0].split(",")]
        if any(names):
            layers.append([n for n in names if n])
    return layers


def layer_violations(units: dict[str, dict[str, str]], layers: list[list[str]]) -> list[str]:
    """Every import of a unit above its importer's layer, and every unit the layers do not list once."""
    rank = {u: i for i, layer in enumerate(layers) for u in layer}
    listed = [u for layer in layers for u in layer]
    problems = [f"{u} is listed {listed.count(u)} times" for u in sorted(set(listed)) if listed.count(u) > 1]
    problems += [f"{u} is in no layer" for u in sorted(units) if u not in rank]
    problems += [f"{u} is listed but is no unit of the package" for u in sorted(rank) if u not in units]
    for a, targets in sorted(units.items()):
        for b, how in sorted(targets.items()):
            if a in rank and b in rank and rank[b] < rank[a]:
                problems.append(f"{a} (layer {rank[a] + 1}) imports {b} above it "
                                f"(layer {rank[b] + 1}): {how}")
    return problems


def test_layer_check_sees_an_import_from_below_and_a_loop_between_units(tmp_path):
    pkg = tmp_path / "jacquard"
    (pkg / "low").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "low" / "__init__.py").write_text("")
    (pkg / "low" / "a.py").write_text("def f():\n    import jacquard.top.b\n")  # inside a function
    (pkg / "top").mkdir()
    (pkg / "top" / "__init__.py").write_text("")
    (pkg / "top" / "b.py").write_text("from jacquard.low import a\n")
    units = unit_graph(import_graph(pkg))
    assert units == {"low": {"top": "jacquard.low.a imports jacquard.top.b (line 2)"},
                     "top": {"low": "jacquard.top.b imports jacquard.low.a (line 1)"}}
    assert find_cycle(units) == ["low", "top", "low"]
    doc = "# x\n\n## Layers\n\n```\ntop      (the upper one)\nlow\n```\n"
    assert documented_layers(doc) == [["top"], ["low"]]
    assert layer_violations(units, documented_layers(doc)) == [
        "low (layer 2) imports top above it (layer 1): jacquard.low.a imports jacquard.top.b (line 2)"]
    (pkg / "low" / "a.py").write_text("")
    units = unit_graph(import_graph(pkg))
    assert find_cycle(units) is None and layer_violations(units, documented_layers(doc)) == []
    assert layer_violations(units, [["top", "low"], ["low"]]) == ["low is listed 2 times"]
    assert layer_violations(units, [["top"]]) == ["low is in no layer"]


def test_top_level_units_form_no_loop():
    units = unit_graph(import_graph())
    assert {"sgt", "service", "learn", "render", "store", "scene", "objects"} <= set(units)
    cycle = find_cycle(units)
    if cycle:
        steps = [units[a][b] for a, b in itertools.pairwise(cycle)]
        raise AssertionError("loop between units " + " → ".join(cycle) + ":\n  " + "\n  ".join(steps))


def test_units_import_only_their_layer_or_below_as_docs_architecture_lists():
    layers = documented_layers(ARCHITECTURE.read_text(encoding="utf-8"))
    assert layers[0] == ["cli"] and ["config", "seeds", "errors"] in layers
    problems = layer_violations(unit_graph(import_graph()), layers)
    assert not problems, "docs/architecture.md's layers do not hold:\n  " + "\n  ".join(problems)
