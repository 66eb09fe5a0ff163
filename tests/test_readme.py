"""README.md stays true: its marked Python examples run, its command-line flags exist.

* Every ```python block preceded by an ``<!-- test -->`` line is executed in a fresh
  subprocess with the repository root as working directory; any exception fails.
* Every ``--flag`` on a ``python experiments/X.py ...`` or ``python benchmarks/X.py ...``
  command line of a ```bash block must appear in that script's ``--help``; every
  inline-code ``--flag`` of the main-job section must be a flag of
  ``experiments/aibo_walk.py``.
"""
import os
import re
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text()

BLOCK = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)


def blocks():
    """(language, code, marked, line number) of every fenced block."""
    out = []
    for m in BLOCK.finditer(TEXT):
        before = TEXT[:m.start()].rstrip().splitlines()
        marked = bool(before) and before[-1].strip() == "<!-- test -->"
        out.append((m.group(1), m.group(2), marked, TEXT[:m.start()].count("\n") + 1))
    return out


EXAMPLES = [(code, line) for lang, code, marked, line in blocks() if lang == "python" and marked]


def _env(base=None):
    """``base`` (default os.environ) with the repository on PYTHONPATH."""
    env = dict(os.environ if base is None else base)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_readme_has_examples():
    assert len(EXAMPLES) >= 4, "README lost its tested examples"


@pytest.mark.parametrize("code,line", EXAMPLES, ids=[f"line{l}" for _, l in EXAMPLES])
def test_readme_example_runs(code, line, cache_env):
    # the test session's persistent compilation cache (tests/conftest.py)
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(cache_env),
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, (f"README example at line {line} failed:\n{code}\n"
                               f"--- stdout ---\n{p.stdout[-3000:]}\n--- stderr ---\n{p.stderr[-5000:]}")


@lru_cache(maxsize=None)
def script_flags(script: str) -> frozenset:
    p = subprocess.run([sys.executable, script, "--help"], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, f"{script} --help failed:\n{p.stderr[-3000:]}"
    return frozenset(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", p.stdout))


FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
COMMAND = re.compile(r"python\s+((?:experiments|benchmarks)/\w+\.py)([^#\n]*)")


def command_lines():
    out = []
    for lang, code, _, line in blocks():
        if lang != "bash":
            continue
        for m in COMMAND.finditer(code):
            out.append((m.group(1), FLAG.findall(m.group(2)), line))
    return out


def test_command_line_flags_exist():
    cmds = command_lines()
    assert any(s == "experiments/aibo_walk.py" for s, _, _ in cmds)
    bad = [(s, f, line) for s, flags, line in cmds for f in flags if f not in script_flags(s)]
    assert not bad, f"README uses flags its scripts do not have: {bad}"


def test_main_job_section_flags_exist():
    sec = re.search(r"^## 2\. The main job\n(.*?)^## ", TEXT, re.S | re.M)
    assert sec, "README lost its main-job section"
    # strip fenced blocks (checked per script above), keep prose and tables
    prose = BLOCK.sub("", sec.group(1))
    mentioned = set()
    for code in re.findall(r"`([^`\n]+)`", prose):
        if "experiments/" in code and "aibo_walk" not in code:
            continue
        mentioned |= set(FLAG.findall(code))
    assert "--resume" in mentioned and "--episode-s" in mentioned
    missing = sorted(mentioned - script_flags("experiments/aibo_walk.py"))
    assert not missing, f"README's main-job section names flags aibo_walk.py lacks: {missing}"


def test_top_commands_verbatim():
    """The two commands of the top section (CI runs the second one, .ci/run)."""
    setup_main = ('python3 -m venv .venv && . .venv/bin/activate && pip install -q -e . '
                  '&& python experiments/aibo_walk.py')
    setup_test = ('python3 -m venv .venv && . .venv/bin/activate && pip install -q -e ".[dev]" '
                  '&& python -m pytest -q -n 2 --dist loadfile\n')
    assert setup_main in TEXT and setup_test in TEXT
    ci = (ROOT / ".ci" / "run").read_text()
    assert setup_test in ci


# ------------------------------------------------------------- the generated results table

def test_results_section_matches_the_result_files():
    """README.md's results table is exactly what the committed result files give."""
    from neuroevo import report
    assert TEXT.count(report.README_BEGIN) == 1 and TEXT.count(report.README_END) == 1
    want = report.readme_results(ROOT)
    assert want in TEXT, ("README.md's results section is stale: run "
                          "`python experiments/make_report.py --readme-only`\n" + want)
    assert "ers7_tuned.json" in want and "default_cpu_run/best.json" in want
    assert "ers7_cpu.json" in want and "ers7_cpu_tuned.json" in want and "ers7_gpu.json" in want


def test_results_section_lists_what_exists(tmp_path):
    """New result files appear when the table is regenerated (with or without a speed
    file); absent ones are not listed; update_readme rewrites only the marked section."""
    import json
    import shutil
    from neuroevo import report
    res = tmp_path / "experiments" / "results"
    (res / "run").mkdir(parents=True)
    src = ROOT / "experiments" / "results"
    shutil.copy(src / "default_cpu_run" / "best.json", res / "run" / "best.json")
    shutil.copy(src / "default_cpu_run" / "speed.json", res / "run" / "speed.json")
    t0 = report.readme_results(tmp_path)
    assert "run/best.json" in t0 and "ers7_cpu" not in t0 and "23.78 / 24.67" in t0
    shutil.copy(src / "default_cpu_run" / "best.json", res / "ers7_cpu.json")
    t1 = report.readme_results(tmp_path)
    assert "experiments/results/ers7_cpu.json" in t1 and "not measured" in t1
    sp = json.loads((src / "default_cpu_run" / "speed.json").read_text())
    sp["mean_speed_cm_s"], sp["falls"] = 12.345, 3
    (res / "ers7_cpu.speed.json").write_text(json.dumps(sp))
    t2 = report.readme_results(tmp_path)
    row = next(x for x in t2.splitlines() if "ers7_cpu.json" in x)
    assert "12.35 / " in row and "| 3 |" in row and "python experiments/aibo_walk.py" in row
    assert t2.index("ers7_cpu.json") < t2.index("run/best.json")  # top level first
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{report.README_BEGIN}\nold table\n{report.README_END}\noutro\n")
    assert report.update_readme(readme, tmp_path)
    assert readme.read_text() == f"intro\n{t2}\noutro\n"
    assert not report.update_readme(readme, tmp_path)
