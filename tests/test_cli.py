"""Every command line can be learnt from its ``--help``: each flag has a description and
lists its choices, the main job's help shows the chosen preset's defaults, one name per
concept across the scripts, and no default writes into ``experiments/results/``."""
import argparse
import dataclasses
import functools
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

from neuroevo.run import config
from neuroevo.run.cli import analyze, ball_protocol, replay, speed, tune, walk

ROOT = Path(__file__).resolve().parents[1]


def _make_report():
    """experiments/make_report.py loaded by its path."""
    spec = importlib.util.spec_from_file_location("make_report",
                                                  ROOT / "experiments" / "make_report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _make_report_parser():
    return _make_report().build_parser()


BENCH = ROOT / "benchmarks"
#: the command-line scripts of benchmarks/ (each has a build_parser())
BENCH_SCRIPTS = ("bench_backends", "bench_cpu_limit", "bench_es", "bench_evolution",
                 "bench_fill", "bench_objectives", "bench_randomization", "bench_rollout",
                 "bench_timestep", "bench_tuning", "run_throughput", "sweep_evolution",
                 "warp_overhead", "warp_profile")


@functools.lru_cache(maxsize=None)
def _bench_module(name):
    """A benchmark script loaded once by its path (it imports ``common`` from its folder)."""
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(f"benchmarks_{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PARSERS = {
    "aibo_walk": lambda: walk.build_parser(),
    "aibo_walk --preset gpu": lambda: walk.build_parser("gpu"),
    "replay": replay.build_parser, "analyze": analyze.build_parser,
    "tune": tune.build_parser, "measure_speed": speed.build_parser,
    "make_report": _make_report_parser, "ball_protocol": ball_protocol.build_parser,
    **{f"benchmarks/{n}.py": functools.partial(lambda n: _bench_module(n).build_parser(), n)
       for n in BENCH_SCRIPTS},
}
#: flags whose default is a committed file the script only reads
# flags whose default names a committed file the script only reads
READ_ONLY_DEFAULTS = {"benchmarks/bench_es.py": {"--controller"},
                      "benchmarks/bench_tuning.py": {"--controller"},
                      "make_report": {"--evolved", "--tuned"}}


def test_every_benchmark_command_line_is_checked():
    """Every script of benchmarks/ that parses a command line is in BENCH_SCRIPTS."""
    with_argparse = {p.stem for p in BENCH.glob("*.py") if "argparse" in p.read_text()}
    assert with_argparse == set(BENCH_SCRIPTS)


def _flags(parser):
    return [a for a in parser._actions if a.option_strings and a.help != argparse.SUPPRESS
            and not isinstance(a, argparse._HelpAction)]


@pytest.mark.parametrize("name", list(PARSERS))
def test_every_flag_has_a_description_and_its_choices(name):
    parser = PARSERS[name]()
    text = parser.format_help()
    bad = [a.option_strings[0] for a in _flags(parser) if not (a.help or "").strip()]
    assert not bad, f"{name}: flags without a description: {bad}"
    for a in _flags(parser):
        if a.choices is not None:
            shown = "{" + ",".join(map(str, a.choices)) + "}"
            assert shown in text, f"{name} {a.option_strings[0]}: choices not shown"
    # and in the printed help: every option line is followed by a description
    lines = text.splitlines()
    for i, ln in enumerate(lines):
        m = re.match(r"^  (-[-\w]+)(?: [A-Z_{][^ ]*)?(?:, (--[-\w]+))?$", ln)
        if m and m.group(1) != "-h":
            nxt = lines[i + 1] if i + 1 < len(lines) else ""
            assert nxt.startswith(" " * 10) and nxt.strip(), f"{name}: {ln.strip()} bare"


@pytest.mark.parametrize("script", ["aibo_walk", "replay"])
def test_help_runs_without_warnings(script):
    """The scripts whose --help imports no jax (the others' parsers are checked above)."""
    p = subprocess.run([sys.executable, str(ROOT / "experiments" / f"{script}.py"), "--help"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "warning" not in (p.stdout + p.stderr).lower()
    assert "usage:" in p.stdout


def _defaults(parser) -> dict:
    """{flag: the default its help text shows} (the text after "(default: ")."""
    out = {}
    for a in _flags(parser):
        help = a.help or ""
        if "(default: " in help:
            out[a.option_strings[0]] = help.rsplit("(default: ", 1)[1].rstrip(")")
    return out


def test_help_shows_the_chosen_presets_defaults():
    for preset in config.PRESETS:
        cfg = config.from_preset(preset)
        shown = _defaults(walk.build_parser(preset))
        for f in dataclasses.fields(config.RunConfig):
            flag = "--" + f.name.replace("_", "-")
            v = getattr(cfg, f.name)
            want = "unset" if v is None else str(v)
            assert flag in shown, f"{flag}: no default shown"
            assert shown[flag] == want, f"--preset {preset} {flag}: {shown[flag]} != {want}"
    # the command line reads --preset before building the help
    p = subprocess.run([sys.executable, str(ROOT / "experiments" / "aibo_walk.py"),
                        "--preset", "gpu", "--help"], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    block = p.stdout[p.stdout.index("  --tune-pop N"):].split("\n  --")[0]
    assert "(default: 512)" in block and "(default: 32)" not in block, block


def test_the_default_run_is_the_plain_command():
    """The cpu preset is RunConfig's defaults, so the default run records the plain command
    (the command results carry in their metadata) and a changed field shows as its flag."""
    assert config.from_preset("cpu") == config.RunConfig().validate()
    assert config.run_command(config.from_preset("cpu")) == "python experiments/aibo_walk.py"
    assert (config.run_command(config.from_preset("cpu", generations=7, dr=False))
            == "python experiments/aibo_walk.py --generations 7 --no-dr")


def test_one_name_per_concept_across_scripts():
    """The tuning flags are the main job's names in tune.py; the scene flag is --scene."""
    walk_flags = {s for a in _flags(walk.build_parser()) for s in a.option_strings}
    tune_flags = {s for a in _flags(tune.build_parser()) for s in a.option_strings}
    for flag in ("--tune-iterations", "--tune-pop", "--tune-sigma", "--tune-lr",
                 "--tune-episode-s"):
        assert flag in walk_flags and flag in tune_flags
    for old in ("--pop", "--episode", "--iterations", "--sigma", "--lr", "--model"):
        assert old not in tune_flags
    for parser in (replay.build_parser(), speed.build_parser(), walk.build_parser(),
                   ball_protocol.build_parser()):
        assert "--scene" in {s for a in _flags(parser) for s in a.option_strings}
    # the old names still parse (committed commands use them), hidden from --help
    a = tune.build_parser().parse_args(["c.json", "--pop", "8", "--episode", "3",
                                        "--iterations", "2"])
    assert (a.tune_pop, a.tune_episode_s, a.tune_iterations) == (8, 3.0, 2)
    assert speed.build_parser().parse_args(["c.json", "--model", "x.xml"]).scene == "x.xml"


@pytest.mark.parametrize("name", ["aibo_walk", "replay", "analyze", "tune", "measure_speed",
                                  "ball_protocol", "make_report",
                                  *(f"benchmarks/{n}.py" for n in BENCH_SCRIPTS)])
def test_no_default_writes_into_the_results_folder(name):
    parser = PARSERS[name]()
    for a in parser._actions:
        if set(a.option_strings) & READ_ONLY_DEFAULTS.get(name, set()):
            assert (ROOT / a.default).is_file(), (name, a.option_strings, a.default)
            continue
        assert "experiments/results" not in str(a.default), (name, a.option_strings)


def test_make_report_records_figures_by_repo_relative_paths():
    """The in-place report's analysis JSON names its figures as the checkout does (no
    absolute path of the machine that made it); other strings and paths stay."""
    mod = _make_report()
    inside = str(ROOT / "docs" / "figures" / "evolved" / "gait.png")
    res = {"figures": {"gait": inside}, "rows": [{"f": inside, "n": 1}], "note": "x",
           "elsewhere": "/elsewhere/a.png"}
    assert mod._relative_paths(res) == {
        "figures": {"gait": "docs/figures/evolved/gait.png"},
        "rows": [{"f": "docs/figures/evolved/gait.png", "n": 1}], "note": "x",
        "elsewhere": "/elsewhere/a.png"}


def test_make_report_writes_only_where_it_is_told(tmp_path, capsys):
    """Without --in-place or --out-dir the report refuses to run (and writes nothing)."""
    mod = _make_report()
    with pytest.raises(SystemExit) as e:
        mod.main(["--evolved", str(tmp_path / "none.json")])
    assert e.value.code == 2
    assert "--in-place" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(SystemExit):
        mod.build_parser().parse_args(["--in-place", "--out-dir", str(tmp_path)])


def test_bench_rollout_physics_takes_comma_separated_choices(capsys):
    parser = _bench_module("bench_rollout").build_parser()
    assert parser.parse_args(["--physics", "jax,warp", "auto"]).physics == ["jax,warp", "auto"]
    for bad in ("jax,mjx", ","):
        with pytest.raises(SystemExit):
            parser.parse_args(["--physics", bad])
        assert "invalid choice" in capsys.readouterr().err
