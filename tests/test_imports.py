"""The package's import graph, module- and function-level imports alike, has no cycle
(the flow is one way; ``controller`` imports nothing of neuroevo), the modules are in the
subpackages of their layers as docs/ARCHITECTURE.md's module table says, no module imports
a higher layer, and no module or function is too long."""
import ast
from pathlib import Path

import neuroevo

ROOT = Path(neuroevo.__file__).parent


def _graph() -> dict[str, set[str]]:
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = ("neuroevo",) + p.relative_to(ROOT).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    graph = {}
    for name, p in mods.items():
        pkg = name if p.name == "__init__.py" else name.rsplit(".", 1)[0]
        seen = set()
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.Import):
                seen |= {a.name for a in n.names}
            elif isinstance(n, ast.ImportFrom):
                m = n.module or ""
                if n.level:
                    base = pkg.split(".")[:len(pkg.split(".")) - (n.level - 1)]
                    m = ".".join(base + ([m] if m else []))
                seen |= {m} | {f"{m}.{a.name}" for a in n.names}
        graph[name] = {d for d in seen if d in mods and d != name}
    return graph


def _cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    graph = _graph()
    assert graph["neuroevo.simulation.rollout"] >= {"neuroevo.core.controller",
                                                    "neuroevo.core.network"}
    assert _cycles(graph) == []


def test_the_cycle_check_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_controller_imports_nothing_of_neuroevo():
    assert _graph()["neuroevo.core.controller"] == set()


def test_engine_does_not_import_the_end_of_run_layer():
    """The flow is one way: experiment script -> report.main_job -> engine.run (evolution,
    export of best.json) -> report.finish_run (measure, tune, figures); the engine imports
    nothing of report / analysis / evaluation, at module or function level."""
    names = _graph()["neuroevo.run.engine"]
    upper = {"neuroevo.run.report", "neuroevo.simulation.evaluate"}
    assert not {x for x in names if x.startswith("neuroevo.analysis") or x in upper}, names
    assert ("neuroevo.simulation.backends" in names
            and "neuroevo.core.export" in names)  # the check sees imports


# ------------------------------------------------------------------ layers
LAYERS = ("core", "simulation", "evolution", "analysis", "run")
ARCHITECTURE = ROOT.parent / "docs" / "ARCHITECTURE.md"


def _layer_of(module: str):
    """A module's layer: the first subpackage under ``neuroevo/`` (``neuroevo.core.config``
    -> ``core``); None for the package's own ``__init__`` and anything outside a layer."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


def _layer_table() -> dict[str, str]:
    """docs/ARCHITECTURE.md's module table: ``| layer | `file` | ...`` rows -> {module
    prefix: layer}; a folder entry (``simulation/backends/``) covers the modules inside it."""
    import re
    out = {}
    for line in ARCHITECTURE.read_text().splitlines():
        m = re.match(r"\| (\w+) \| `([\w/.]+)`", line)
        if m and m.group(1) in LAYERS:
            path = m.group(2).removesuffix(".py").rstrip("/").replace("/", ".")
            out["neuroevo." + path] = m.group(1)
    return out


def _table_entry(module: str, table: dict[str, str]):
    """The table's row of a module: its own, else the nearest folder above it; a layer's
    folder itself (``neuroevo.core``) is no row of its modules. None if there is none."""
    parts = module.split(".")
    for n in range(len(parts), 2, -1):
        if ".".join(parts[:n]) in table:
            return ".".join(parts[:n])
    return None


def _table_mismatches(modules, table) -> list[str]:
    """Modules (other than ``neuroevo`` and the layer packages' ``__init__``) outside a layer
    subpackage, without a row in the table, or whose row gives another layer than the path."""
    bad = []
    for m in sorted(modules):
        if m == "neuroevo" or (m.count(".") == 1 and _layer_of(m)):
            continue
        layer, row = _layer_of(m), _table_entry(m, table)
        if layer is None:
            bad.append(f"{m}: not in a layer subpackage of neuroevo/ ({', '.join(LAYERS)})")
        elif row is None:
            bad.append(f"{m}: no row in docs/ARCHITECTURE.md's module table")
        elif table[row] != layer:
            bad.append(f"{m}: in {layer}/, but the table's row {row} says {table[row]}")
    return bad


def test_every_module_is_in_the_table_with_its_layer():
    """Every module lives in the subpackage of its layer (``neuroevo/core/``, ...,
    ``neuroevo/run/``), and docs/ARCHITECTURE.md's module table has it in that layer."""
    assert _table_mismatches(_graph(), _layer_table()) == []


def test_every_table_row_names_a_file_of_the_package():
    table = _layer_table()
    missing = [m for m in table
               if not (ROOT.parent / (m.replace(".", "/") + ".py")).is_file()
               and not (ROOT.parent / m.replace(".", "/") / "__init__.py").is_file()]
    assert not missing, f"rows of docs/ARCHITECTURE.md naming no module: {missing}"


def test_the_table_check_sees_a_wrong_or_missing_row():
    table = {"neuroevo.core.a": "core", "neuroevo.core.b": "simulation",
             "neuroevo.simulation.envs": "simulation"}
    mods = ["neuroevo", "neuroevo.core", "neuroevo.core.a", "neuroevo.core.b",
            "neuroevo.core.c", "neuroevo.simulation.envs.x", "neuroevo.x"]
    assert _table_mismatches(mods, table) == [
        "neuroevo.core.b: in core/, but the table's row neuroevo.core.b says simulation",
        "neuroevo.core.c: no row in docs/ARCHITECTURE.md's module table",
        "neuroevo.x: not in a layer subpackage of neuroevo/ (core, simulation, evolution, "
        "analysis, run)"]


def _upward(graph) -> list[str]:
    """Imports of a module from a higher layer than its own (the package's ``__init__``,
    its public facade, is above them all)."""
    rank = {name: i for i, name in enumerate(LAYERS)}
    up = []
    for m, deps in graph.items():
        lm = _layer_of(m)
        if lm is None:
            continue
        for d in deps:
            ld = _layer_of(d)
            if ld is not None and rank[ld] > rank[lm]:
                up.append(f"{m} ({lm}) imports {d} ({ld})")
    return sorted(up)


def test_no_module_imports_a_higher_layer():
    """The layer order of docs/ARCHITECTURE.md (core < simulation < evolution < analysis <
    run), for module- and function-level imports; a module's layer is its subpackage."""
    graph, table = _graph(), _layer_table()
    assert _upward(graph) == []
    # the check reads the real table: these three layers are as the document says
    assert ([table[_table_entry(m, table)] for m in (
        "neuroevo.core.controller", "neuroevo.simulation.backends.cmujoco",
        "neuroevo.run.cli.walk")] == ["core", "simulation", "run"])


def test_the_layer_check_sees_an_upward_import():
    graph = {"neuroevo.core.a": {"neuroevo.simulation.c"}, "neuroevo.run.b": {"neuroevo.core.a"},
             "neuroevo.simulation.c.x": {"neuroevo.core.a", "neuroevo.run.b", "neuroevo"}}
    assert _upward(graph) == [
        "neuroevo.core.a (core) imports neuroevo.simulation.c (simulation)",
        "neuroevo.simulation.c.x (simulation) imports neuroevo.run.b (run)"]


# ------------------------------------------------------------------ sizes
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 60


def _sizes(files) -> tuple[list[str], list[str]]:
    """Modules over MAX_MODULE_LINES lines and functions (methods and nested functions
    too, from the ``def`` line to the last line of the body) over MAX_FUNCTION_LINES."""
    long_modules, long_functions = [], []
    for p, text in files:
        n = len(text.splitlines())
        if n > MAX_MODULE_LINES:
            long_modules.append(f"{p}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    long_functions.append(f"{p}:{node.lineno} {node.name}: {length} lines")
    return long_modules, long_functions


def test_no_long_module_and_no_long_function():
    files = [(p.relative_to(ROOT.parent).as_posix(), p.read_text())
             for p in sorted(ROOT.rglob("*.py"))]
    assert _sizes(files) == ([], [])


def test_the_size_check_sees_a_long_module_and_a_long_function():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    long_def = f"def f():\n{body}\n"                     # 61 lines
    short_def = "def g():\n" + "\n".join(body.splitlines()[1:]) + "\n"   # 60 lines
    filler = "\n" * (MAX_MODULE_LINES - 60)
    assert _sizes([("a.py", long_def), ("b.py", short_def + filler)]) == (
        [], ["a.py:1 f: 61 lines"])
    big = short_def + "\n" * (MAX_MODULE_LINES - 59)
    assert _sizes([("c.py", big)])[0] == [f"c.py: {MAX_MODULE_LINES + 1} lines"]
