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
