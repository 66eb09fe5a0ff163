"""The run config's command-line flags (argparse, standard library): ``--preset``,
``--nominal`` and one flat ``--field-name`` per field of :class:`~neuroevo.run.config.RunConfig`,
the names every committed command line uses, grouped by config section in ``--help``,
which shows the chosen ``--preset``'s defaults. Each flag's help text and allowed values
are the field's own (:func:`neuroevo.core.config.opt`)."""
from __future__ import annotations

import argparse
from dataclasses import fields

from neuroevo.run.config import GROUPS, NOMINAL, PRESETS, SECTIONS, RunConfig, from_preset


#: What each section configures and the modules that read it (the ``--help`` sections).
SECTION_HELP: dict[str, str] = {s.SECTION: s.ABOUT for s in SECTIONS}


def add_arguments(parser: argparse.ArgumentParser, preset: str = "cpu") -> None:
    """Add ``--preset`` and one ``--flag`` per config field, in one ``--help`` section per
    config group, each with its help text, its allowed values and the default of
    ``preset`` (the flag's own default is None: take the preset's value)."""
    parser.add_argument("--preset", default="cpu", choices=sorted(PRESETS),
                        help="named preset that the flags below override; --help shows "
                             "the chosen preset's defaults (default: cpu)")
    shown = RunConfig(**PRESETS.get(preset, {}))
    parser.add_argument("--nominal", action="store_true",
                        help="evolve and tune the nominal robot: no domain randomisation, "
                             "no delays, the mean over starts (sets " +
                             ", ".join(f"{k}={v}" for k, v in NOMINAL.items()) +
                             "; other flags still override)")
    by_name = {f.name: f for f in fields(RunConfig)}
    for group, names in GROUPS.items():
        section = parser.add_argument_group(group, SECTION_HELP.get(group))
        for name in names:
            f = by_name[name]
            flag = "--" + name.replace("_", "-")
            value = getattr(shown, name)
            help = f"{f.metadata['help']} (default: {'unset' if value is None else value})"
            if f.type in ("bool", bool):
                section.add_argument(flag, dest=name, action=argparse.BooleanOptionalAction,
                                     default=None, help=help)
            else:
                typ = {"int": int, "float": float, "str": str,
                       "float | None": float}.get(str(f.type), str)
                choices = f.metadata["choices"]
                metavar = None if choices else {int: "N", float: "X"}.get(typ, "STR")
                section.add_argument(flag, dest=name, type=typ, default=None,
                                     choices=choices, metavar=metavar, help=help)


def preset_of(argv) -> str:
    """The ``--preset`` value of a command line (``cpu`` if absent), read before the full
    parse so that ``--help`` can show that preset's defaults."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="cpu")
    return pre.parse_known_args(argv)[0].preset


def from_args(args: argparse.Namespace) -> RunConfig:
    """The config of parsed flags: the ``--preset``'s values, ``--nominal``'s fields,
    then every flag given (validated)."""
    overrides = {f.name: getattr(args, f.name) for f in fields(RunConfig)
                 if getattr(args, f.name, None) is not None}
    if getattr(args, "nominal", False):
        overrides = {**NOMINAL, **overrides}
    return from_preset(args.preset, **overrides)
