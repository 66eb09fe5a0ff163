"""The package's import graph, module- and function-level imports alike, has no cycle
(the flow is one way; ``controller`` imports nothing of neuroevo)."""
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
    assert graph["neuroevo.rollout"] >= {"neuroevo.controller", "neuroevo.network"}
    assert _cycles(graph) == []


def test_the_cycle_check_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_controller_imports_nothing_of_neuroevo():
    assert _graph()["neuroevo.controller"] == set()


def test_engine_does_not_import_the_end_of_run_layer():
    """The flow is one way: experiment script -> report.main_job -> engine.run (evolution,
    export of best.json) -> report.finish_run (measure, tune, figures); the engine imports
    nothing of report / analysis / evaluation, at module or function level."""
    names = _graph()["neuroevo.engine"]
    upper = {"report", "analysis", "plots", "evaluate", "render", "tune", "tuning"}
    assert not {x for x in names - {"neuroevo"} if x.split(".")[1] in upper}, names
    assert "neuroevo.backends" in names and "neuroevo.export" in names  # the check sees imports


# ------------------------------------------------------------------ layers
LAYERS = ("core", "simulation", "evolution", "analysis", "run")
ARCHITECTURE = ROOT.parent / "docs" / "ARCHITECTURE.md"


def _layer_table() -> dict[str, str]:
    """docs/ARCHITECTURE.md's module table: ``| layer | `file` | ...`` rows -> {module
    prefix: layer}; a folder entry (``backends/``) covers the modules inside it."""
    import re
    out = {}
    for line in ARCHITECTURE.read_text().splitlines():
        m = re.match(r"\| (\w+) \| `([\w/.]+)`", line)
        if m and m.group(1) in LAYERS:
            path = m.group(2).removesuffix(".py").rstrip("/").replace("/", ".")
            out["neuroevo." + path] = m.group(1)
    return out


def _layer_of(module: str, table: dict[str, str]):
    parts = module.split(".")
    for n in range(len(parts), 1, -1):
        if ".".join(parts[:n]) in table:
            return table[".".join(parts[:n])]
    return None


def test_every_module_has_a_layer():
    table = _layer_table()
    missing = sorted(m for m in _graph() if m != "neuroevo" and _layer_of(m, table) is None)
    assert not missing, f"modules without a layer in docs/ARCHITECTURE.md: {missing}"


def _upward(graph, table) -> list[str]:
    """Imports of a module from a higher layer than its own (the package's ``__init__``,
    its public facade, is above them all)."""
    rank = {name: i for i, name in enumerate(LAYERS)}
    up = []
    for m, deps in graph.items():
        if m == "neuroevo":
            continue
        lm = _layer_of(m, table)
        for d in deps - {"neuroevo"}:
            ld = _layer_of(d, table)
            if ld is not None and rank[ld] > rank[lm]:
                up.append(f"{m} ({lm}) imports {d} ({ld})")
    return sorted(up)


def test_no_module_imports_a_higher_layer():
    """The layer order of docs/ARCHITECTURE.md (core < simulation < evolution < analysis <
    run), for module- and function-level imports."""
    graph, table = _graph(), _layer_table()
    assert _upward(graph, table) == []
    # the check reads the real table: these three layers are as the document says
    assert (_layer_of("neuroevo.controller", table), _layer_of("neuroevo.backends.cmujoco", table),
            _layer_of("neuroevo.cli.walk", table)) == ("core", "simulation", "run")


def test_the_layer_check_sees_an_upward_import():
    table = {"neuroevo.a": "core", "neuroevo.b": "run", "neuroevo.c": "simulation"}
    graph = {"neuroevo.a": {"neuroevo.c"}, "neuroevo.b": {"neuroevo.a"},
             "neuroevo.c.x": {"neuroevo.a", "neuroevo.b"}}
    assert _upward(graph, table) == ["neuroevo.a (core) imports neuroevo.c (simulation)",
                                     "neuroevo.c.x (simulation) imports neuroevo.b (run)"]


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
