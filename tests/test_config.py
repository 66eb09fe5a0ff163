"""The run config's observable behaviour, as recorded in tests/data/config_snapshot.json:
every recorded run folder's config.yaml loads to the same config and saves to the same
text, the presets' (and other configs') command lines, the sections and their fields,
the flags' ``--help`` and every rule's error message; the sections' modules import no
jax, MuJoCo or orbax."""
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from neuroevo.run import config
from neuroevo.run.cli import walk

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOT = json.loads((ROOT / "tests" / "data" / "config_snapshot.json").read_text())


def _config(case):
    if "file" in case:
        return config.load_config(ROOT / case["file"])
    return config.from_preset(case["preset"], **case["overrides"])


@pytest.mark.parametrize("name", sorted(SNAPSHOT["configs"]))
def test_config_fields_yaml_and_command(name, tmp_path):
    case = SNAPSHOT["configs"][name]
    cfg = _config(case)
    assert cfg.to_dict() == case["fields"]
    config.save_config(cfg, tmp_path / "config.yaml")
    assert (tmp_path / "config.yaml").read_text() == case["yaml"]
    assert config.run_command(cfg) == case["command"]
    assert config.load_config(tmp_path / "config.yaml") == cfg


def test_sections_are_those_recorded():
    assert {k: list(v) for k, v in config.GROUPS.items()} == SNAPSHOT["groups"]
    assert list(config.GROUPS) == list(SNAPSHOT["groups"])


def test_every_committed_config_yaml_has_the_sections_layout():
    """Each grouped config.yaml in experiments/results: the sections in GROUPS' order, each
    with its fields in the section's order (a field added since may be missing)."""
    files = sorted((ROOT / "experiments" / "results").rglob("config.yaml"))
    assert files
    for p in files:
        data = yaml.safe_load(p.read_text())
        config.load_config(p)
        if not isinstance(data.get("run"), dict):
            continue                               # flat: a run folder before the sections
        assert list(data) == [g for g in config.GROUPS if g in data], p
        for g, values in data.items():
            assert list(values) == [n for n in config.GROUPS[g] if n in values], (p, g)


@pytest.mark.parametrize("preset", sorted(SNAPSHOT["help"]))
def test_help_of_the_flags(preset, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit):
        walk.main(["--preset", preset, "--help"], prog="aibo_walk.py")
    text = capsys.readouterr().out
    assert text[text.index("\noptions:"):] == SNAPSHOT["help"][preset]


@pytest.mark.parametrize("name", sorted(SNAPSHOT["errors"]))
def test_error_messages(name):
    case = SNAPSHOT["errors"][name]
    with pytest.raises(ValueError) as e:
        config.from_preset("cpu", **case["overrides"])
    assert str(e.value) == case["message"]


def test_command_order_names_every_field_once():
    names = [f.name for f in dataclasses.fields(config.RunConfig)]
    assert sorted(config.COMMAND_ORDER) == sorted(names)


def test_the_config_imports_no_jax_mujoco_or_orbax():
    code = ("import sys; import neuroevo.run.config_flags\n"
            "heavy = [m for m in ('jax', 'mujoco', 'orbax') if m in sys.modules]\n"
            "assert not heavy, heavy\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
