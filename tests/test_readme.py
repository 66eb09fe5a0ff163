"""README.md and docs/*.md stay true: their marked Python examples run, their command-line
flags exist, docs/cli.md is the scripts' current --help, README.md stays short.

* Every ```python block preceded by an ``<!-- test -->`` line is executed in a fresh
  subprocess with the repository root as working directory; any exception fails.
* Every ``--flag`` on a ``python experiments/X.py ...`` or ``python benchmarks/X.py ...``
  command line of a ```bash block must appear in that script's ``--help``; every
  inline-code ``--flag`` of docs/guide.md's main-job section must be a flag of
  ``experiments/aibo_walk.py``.
"""
import os
import re
import runpy
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text()
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = {p.relative_to(ROOT).as_posix(): p.read_text() for p in [README] + DOCS}
GUIDE = PAGES["docs/guide.md"]
README_MAX_BYTES = 12_000

BLOCK = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)


def blocks(text):
    """(language, code, marked, line number) of every fenced block of ``text``."""
    out = []
    for m in BLOCK.finditer(text):
        before = text[:m.start()].rstrip().splitlines()
        marked = bool(before) and before[-1].strip() == "<!-- test -->"
        out.append((m.group(1), m.group(2), marked, text[:m.start()].count("\n") + 1))
    return out


EXAMPLES = [(page, code, line) for page, text in PAGES.items()
            for lang, code, marked, line in blocks(text) if lang == "python" and marked]


def _env(base=None):
    """``base`` (default os.environ) with the repository on PYTHONPATH and the help
    formatted for docs/make_cli.py's width."""
    env = dict(os.environ if base is None else base)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["COLUMNS"] = "100"
    return env


def test_pages_have_examples():
    assert len(EXAMPLES) >= 6, "the docs lost their tested examples"
    pages = {page for page, _, _ in EXAMPLES}
    assert {"docs/api.md", "docs/guide.md", "docs/controller-format.md",
            "docs/robot.md"} <= pages, pages


def test_readme_is_short():
    size = len(README.read_bytes())
    assert size <= README_MAX_BYTES, (f"README.md is {size} bytes, over {README_MAX_BYTES}: "
                                      "move detail to docs/")


@pytest.mark.parametrize("page,code,line", EXAMPLES,
                         ids=[f"{page}:{line}" for page, _, line in EXAMPLES])
def test_example_runs(page, code, line, cache_env):
    # the test session's persistent compilation cache (tests/conftest.py)
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(cache_env),
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, (f"{page}: example at line {line} failed:\n{code}\n"
                               f"--- stdout ---\n{p.stdout[-3000:]}\n"
                               f"--- stderr ---\n{p.stderr[-5000:]}")


@lru_cache(maxsize=None)
def script_help(script: str) -> str:
    p = subprocess.run([sys.executable, script, "--help"], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, f"{script} --help failed:\n{p.stderr[-3000:]}"
    return p.stdout


def script_flags(script: str) -> frozenset:
    return frozenset(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", script_help(script)))


FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
COMMAND = re.compile(r"python\s+((?:experiments|benchmarks|docs)/\w+\.py)([^#\n]*)")


def command_lines():
    """(page, script, flags, line) of every script command line in a bash block."""
    out = []
    for page, text in PAGES.items():
        for lang, code, _, line in blocks(text):
            if lang != "bash":
                continue
            for m in COMMAND.finditer(code):
                out.append((page, m.group(1), FLAG.findall(m.group(2)), line))
    return out


def test_command_line_flags_exist():
    cmds = command_lines()
    assert any(s == "experiments/aibo_walk.py" for _, s, _, _ in cmds)
    assert {page for page, _, _, _ in cmds} >= {"README.md", "docs/guide.md",
                                                 "docs/benchmarks.md"}
    bad = [(page, s, f, line) for page, s, flags, line in cmds for f in flags
           if f not in script_flags(s)]
    assert not bad, f"the docs use flags their scripts do not have: {bad}"


def test_main_job_section_flags_exist():
    sec = re.search(r"^## The main job\n(.*?)^## ", GUIDE, re.S | re.M)
    assert sec, "docs/guide.md lost its main-job section"
    # strip fenced blocks (checked per script above), keep prose and tables
    prose = BLOCK.sub("", sec.group(1))
    mentioned = set()
    for code in re.findall(r"`([^`\n]+)`", prose):
        if "experiments/" in code and "aibo_walk" not in code:
            continue
        mentioned |= set(FLAG.findall(code))
    assert "--resume" in mentioned and "--episode-s" in mentioned
    missing = sorted(mentioned - script_flags("experiments/aibo_walk.py"))
    assert not missing, ("docs/guide.md's main-job section names flags aibo_walk.py lacks: "
                         f"{missing}")


def test_top_commands_verbatim():
    """The two commands of the top section (CI runs the second one, .ci/run)."""
    setup_main = ('python3 -m venv .venv && . .venv/bin/activate && pip install -q -e . '
                  '&& python experiments/aibo_walk.py')
    setup_test = ('python3 -m venv .venv && . .venv/bin/activate && pip install -q -e ".[dev]" '
                  '&& python -m pytest -q -n 2 --dist loadfile -m "not slow"\n')
    assert setup_main in TEXT and setup_test in TEXT
    ci = (ROOT / ".ci" / "run").read_text()
    assert setup_test in ci


def test_links_to_files_exist():
    """Every relative link of README.md and docs/*.md names a file or folder of the
    repository (anchors aside)."""
    bad = []
    for page, text in PAGES.items():
        base = (ROOT / page).parent
        for target in re.findall(r"\]\(([^)\s]+)\)", BLOCK.sub("", text)):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            if not (base / target.split("#")[0]).exists():
                bad.append((page, target))
    assert not bad, f"links to files that do not exist: {bad}"


def test_cli_reference_is_current():
    """docs/cli.md is what docs/make_cli.py writes from today's --help."""
    cli = runpy.run_path(str(ROOT / "docs" / "make_cli.py"))
    text = (ROOT / "docs" / "cli.md").read_text()
    if f"printed by Python {cli['python_version']()} " not in text:
        pytest.skip("docs/cli.md was written by another Python version (argparse's layout "
                    "differs between versions)")
    want = cli["cli_markdown"]({s: cli["normalise"](script_help(s)) for s in cli["scripts"]()})
    assert text == want, "docs/cli.md is stale: run `python docs/make_cli.py`"


# ------------------------------------------------------------- the generated results table

def test_results_section_matches_the_result_files():
    """README.md's results table is exactly what the committed result files give: one row
    per result, each with a short command."""
    from neuroevo.run import report
    assert TEXT.count(report.README_BEGIN) == 1 and TEXT.count(report.README_END) == 1
    want = report.readme_results(ROOT)
    assert want in TEXT, ("README.md's results section is stale: run "
                          "`python experiments/make_report.py --readme-only`\n" + want)
    for name in ("ers7_tuned.json", "ers7_ball.json", "ers7_ball_tuned.json", "ers7_cpu.json",
                 "ers7_cpu_tuned.json", "ers7_gpu.json"):
        assert f"(experiments/results/{name})" in want, name
    rows = [r for r in want.splitlines() if r.startswith("| [")]
    # one copy of each result: no two committed controller files hold the same network
    assert len(rows) == len(report._result_files(ROOT))
    for r in rows:
        assert len(r.split(" | ")) == 7, r
        cmd = r.rsplit(" | ", 1)[1].removesuffix(" |")   # the last cell, without the row end
        assert len(re.sub(r" \(tuning stage.*", "", cmd)) <= report.SHORT_COMMAND + 4, cmd


def test_short_command():
    from neuroevo.run import report
    assert report._short_command("python experiments/aibo_walk.py") == \
        "python experiments/aibo_walk.py"
    long = "python experiments/tune.py a.json --out b.json " + "--sigma 0.04 " * 10
    short = report._short_command(long.strip())
    assert short.endswith(" …") and len(short) <= report.SHORT_COMMAND + 2
    assert long.startswith(short[:-2]) and long[len(short) - 2] == " "   # whole words
    assert report._machine("backend mjx; NVIDIA H100 80GB HBM3 (as recorded; jax version "
                           "not recorded)", "mjx") == "NVIDIA H100 80GB HBM3 (mjx)"
    assert report._machine("backend cmujoco; jax 0.10.2 on cpu (cpu); CPU AMD EPYC x2",
                           "cmujoco") == "CPU AMD EPYC x2 (cmujoco)"
    assert report._machine(None, None) == "not recorded"
    assert report._machine("backend mjx; jax 0.11.2 on gpu (NVIDIA H100 80GB HBM3); CPU "
                           "Intel(R) Xeon(R) Processor x16", "mjx, warp") \
        == "NVIDIA H100 80GB HBM3 (mjx, warp)"


def test_results_section_lists_what_exists(tmp_path):
    """New result files appear when the table is regenerated (with or without a speed
    file, with or without a robustness report); absent ones are not listed; files of the
    same network share a row; update_readme rewrites only the marked section."""
    import json
    import shutil
    from neuroevo.run import report
    res = tmp_path / "experiments" / "results"
    (res / "run").mkdir(parents=True)
    src = ROOT / "experiments" / "results"
    shutil.copy(src / "ers7_cpu.json", res / "run" / "best.json")
    shutil.copy(src / "ers7_cpu.speed.json", res / "run" / "speed.json")
    t0 = report.readme_results(tmp_path)
    row0 = next(x for x in t0.splitlines() if "run/best.json" in x)
    assert "ers7_gpu" not in t0 and "| 22.86 / 23.49 | not measured | 0 |" in row0
    assert "| `python experiments/aibo_walk.py` |" in row0 and "| not recorded |" in row0
    shutil.copy(src / "ers7_gpu.json", res / "ers7_gpu.json")       # another network
    t1 = report.readme_results(tmp_path)
    row = next(x for x in t1.splitlines() if "ers7_gpu.json" in x)
    assert "(experiments/results/ers7_gpu.json)" in row and "| not measured | not measured |" in row
    sp = json.loads((src / "ers7_cpu.speed.json").read_text())
    sp["mean_speed_cm_s"], sp["n_success"], sp["falls"] = 12.345, 7, 3
    (res / "ers7_gpu.speed.json").write_text(json.dumps(sp))
    (res / "robustness").mkdir()
    (res / "robustness" / "ers7_gpu.json").write_text(json.dumps(
        {"controller": {"source": "experiments/results/ers7_gpu.json"}, "trials": 4,
         "nominal": {"name": "nominal", "mean_speed_all_cm_s": 12.3, "falls": 0},
         "grid": [{"name": "foot friction x0.5", "mean_speed_all_cm_s": 9.876, "falls": 2},
                  {"name": "payload +10 %", "mean_speed_all_cm_s": 11.0, "falls": 0}]}))
    t2 = report.readme_results(tmp_path)
    row = next(x for x in t2.splitlines() if "ers7_gpu.json" in x)
    # the worst case is the lowest row of the whole report
    assert ("| 12.35 / 23.49 (7/10 trials, 3 falls) | 9.88 (foot friction x0.5; 4 trials a "
            "row) |") in row
    assert "python experiments/aibo_walk.py" in row
    assert t2.index("ers7_gpu.json") < t2.index("run/best.json")  # top level first
    # the same network under a second name, its metadata changed: one row, both names,
    # the speed found through either file
    d = json.loads((res / "run" / "best.json").read_text())
    d["metadata"]["code_version"] = "abc1234"
    (res / "ers7_same.json").write_text(json.dumps(d))
    t3 = report.readme_results(tmp_path)
    rows = [x for x in t3.splitlines() if x.startswith("| [")]
    assert len(rows) == 2
    assert ("[`ers7_same.json`](experiments/results/ers7_same.json) = "
            "[`run/best.json`](experiments/results/run/best.json) | 22.86 / 23.49 |") in rows[1]
    assert "| `abc1234` |" in rows[1]
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{report.README_BEGIN}\nold table\n{report.README_END}\noutro\n")
    assert report.update_readme(readme, tmp_path)
    assert readme.read_text() == f"intro\n{t3}\noutro\n"
    assert not report.update_readme(readme, tmp_path)
