"""The add-on's import graph flows one way (plain pytest, no Blender: the modules are parsed with
ast, never imported).

Every module sits in one layer; it imports add-on modules of lower layers, or of its own layer
listed after it, so the graph has no cycle; and no add-on import hides inside a function (the way
cycles used to be held together)."""
import ast
from pathlib import Path

import pytest

ADDON = Path(__file__).resolve().parents[2] / "addon" / "tsplinemm_blender"
PACKAGE = ADDON.name

# Highest layer first. A module may import the modules of lower layers and those listed after it
# in its own layer (the order of __init__.py's docstring).
LAYERS = {
    "register": ("__init__",),
    "UI": ("operators", "panels", "properties", "preferences"),
    "logic": ("sequence_fit", "live_edit", "capture", "engine_export", "texture_bake", "key_transfer", "face_actions", "landmarks", "fitting", "face_sync", "face_data", "head", "shape_keys",
              "model_cache", "key_names"),
    "base": ("mesh_data", "native", "settings", "constants"),
}


def addon_imports(source, module_names):
    """(imported module, line, inside a function) for every import of an add-on module, at any
    nesting level: `from . import x`, `from .x import y`, `import tsplinemm_blender.x`."""
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom):
                if child.level == 1 and child.module is None:
                    targets = [a.name for a in child.names if a.name in module_names]
                elif child.level == 1:
                    targets = [child.module.split(".")[0]]
                elif child.level == 0 and child.module and child.module.split(".")[0] == PACKAGE:
                    parts = child.module.split(".")
                    targets = [parts[1]] if len(parts) > 1 else [a.name for a in child.names if a.name in module_names]
                else:
                    targets = []
                out.extend((t, child.lineno, in_function) for t in targets)
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    parts = alias.name.split(".")
                    if parts[0] == PACKAGE and len(parts) > 1:
                        out.append((parts[1], child.lineno, in_function))
            visit(child, nested)

    visit(ast.parse(source), False)
    return out


def find_cycle(graph):
    """One import cycle as [a, b, ..., a], or None."""
    state, stack = {}, []

    def dfs(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = dfs(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = dfs(node)
            if cycle:
                return cycle
    return None


def problems(sources, layers):
    """What breaks the rules, one line each ([] when the graph is fine). sources: module name ->
    source text; layers: layer name -> module names, highest layer first."""
    rank = {m: i for i, names in enumerate(layers.values()) for m in names}
    position = {m: j for names in layers.values() for j, m in enumerate(names)}
    layer_of = {m: name for name, names in layers.items() for m in names}
    out = [f"{m}: in no layer" for m in sorted(sources) if m not in rank]
    out += [f"layer {layer_of[m]} lists {m}, which does not exist" for m in sorted(rank) if m not in sources]
    graph = {}
    for module, source in sorted(sources.items()):
        graph[module] = set()
        for target, line, in_function in addon_imports(source, set(sources)):
            if target not in sources:
                out.append(f"{module}:{line} imports {target}, which is not an add-on module")
                continue
            graph[module].add(target)
            if in_function:
                out.append(f"{module}:{line} imports {target} inside a function")
            if module in rank and target in rank and rank[target] < rank[module]:
                out.append(f"{module}:{line} ({layer_of[module]}) imports {target} from the higher layer "
                           f"{layer_of[target]}")
            elif module in rank and target in rank and rank[target] == rank[module] and \
                    position[target] < position[module]:
                out.append(f"{module}:{line} imports {target}, listed before it in layer {layer_of[module]}")
            if target == module:
                out.append(f"{module}:{line} imports itself")
    cycle = find_cycle({m: {t for t in ts if t != m} for m, ts in graph.items()})
    if cycle:
        out.append("import cycle: " + " -> ".join(cycle))
    return out


def addon_sources():
    return {p.stem: p.read_text(encoding="utf-8") for p in sorted(ADDON.glob("*.py"))}


def test_addon_imports_flow_one_way():
    assert problems(addon_sources(), LAYERS) == []


def test_every_addon_module_says_what_it_holds():
    for name, source in addon_sources().items():
        doc = ast.get_docstring(ast.parse(source))
        assert doc and len(doc.split()) >= 5, f"{name}.py: no module docstring saying what it holds"


# The checker itself must be able to fail.

FAKE_LAYERS = {"ui": ("ops",), "logic": ("a", "b", "c"), "base": ("low",)}


def fake(**overrides):
    sources = {"ops": "from . import a\n", "a": "from . import b, low\n", "b": "from .c import thing\n",
               "c": "import os\nfrom . import low\n", "low": "import numpy as np\n"}
    sources.update(overrides)
    return sources


def test_checker_accepts_a_clean_fake_graph():
    assert problems(fake(), FAKE_LAYERS) == []


def test_checker_finds_a_cycle():
    found = problems(fake(c="from . import a\n"), FAKE_LAYERS)
    assert found == ["c:1 imports a, listed before it in layer logic", "import cycle: a -> b -> c -> a"]
    assert find_cycle({"x": {"y"}, "y": {"z"}, "z": {"y"}}) == ["y", "z", "y"]
    assert find_cycle({"x": {"y"}, "y": {"z"}, "z": set()}) is None


def test_checker_keeps_the_order_inside_a_layer():
    assert problems(fake(b="from . import a\n", a="from . import low\n"), FAKE_LAYERS) == [
        "b:1 imports a, listed before it in layer logic"]


def test_checker_finds_a_cycle_held_together_inside_a_function():
    found = problems(fake(c="def late():\n    if True:\n        from .a import x\n    return x\n"), FAKE_LAYERS)
    assert "c:3 imports a inside a function" in found
    assert "import cycle: a -> b -> c -> a" in found


def test_checker_finds_an_upward_import():
    found = problems(fake(low="from . import ops\n"), FAKE_LAYERS)
    assert "low:1 (base) imports ops from the higher layer ui" in found
    found = problems(fake(low="import tsplinemm_blender.b\n"), FAKE_LAYERS)
    assert "low:1 (base) imports b from the higher layer logic" in found


def test_checker_finds_modules_outside_the_layers():
    found = problems(fake(extra="x = 1\n"), FAKE_LAYERS)
    assert found == ["extra: in no layer"]
    sources = fake()
    del sources["low"]
    sources["c"] = "x = 1\n"
    sources["a"] = "from . import b\n"
    assert problems(sources, FAKE_LAYERS) == ["layer base lists low, which does not exist"]


@pytest.mark.parametrize("source, target", [("from . import c as other\n", "c"), ("from .c.sub import y\n", "c"),
                                            ("from tsplinemm_blender import c\n", "c"),
                                            ("from tsplinemm_blender.c import y\n", "c")])
def test_checker_sees_every_spelling_of_an_import(source, target):
    assert [t for t, _line, _f in addon_imports(source, {"c"})] == [target]


def test_init_docstring_shows_the_layers_as_declared():
    """__init__.py's docstring table (layer, module, what it holds) is the LAYERS above."""
    doc = ast.get_docstring(ast.parse((ADDON / "__init__.py").read_text(encoding="utf-8")), clean=False)
    table, layer = {}, None
    for line in doc.splitlines():
        words = line.split()
        if not line.startswith("  ") or len(words) < 2:
            continue
        if not line.startswith("   "):  # a layer's first row
            layer = words[0]
            words = words[1:]
        table.setdefault(layer, []).append(words[0])
    assert {name: tuple(modules) for name, modules in table.items()} == LAYERS


def test_the_native_fit_is_called_in_one_function():
    """fitting.run_fit is the add-on's only call of Fitter.fit (the fit's options change in one place)."""
    calls = []
    for name, source in addon_sources().items():
        tree = ast.parse(source)
        for function in [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]:
            calls += [(name, function.name) for n in ast.walk(function)
                      if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "fit"]
    assert calls == [("fitting", "run_fit")]
