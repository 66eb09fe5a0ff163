"""The run config's sections: their machinery, and the core layer's section (network).

The run config (:class:`neuroevo.run.config.RunConfig`) is composed of sections, one
frozen dataclass each (a :class:`Section`), defined in the ``config`` module of the layer
whose modules read its settings: ``network`` here; ``task`` and ``robustness`` in
:mod:`neuroevo.simulation.config`; ``evolution`` in :mod:`neuroevo.evolution.config`;
``tuning`` in :mod:`neuroevo.analysis.config`; ``run``, ``protocol`` and ``checkpoints`` in
:mod:`neuroevo.run.config`. These modules, rather than the modules that read the
settings, hold the sections because they import no jax, MuJoCo or orbax (the readers do,
and take seconds to import): the command line's ``--help`` and reading a run folder's
``config.yaml`` stay light (tests/test_config.py checks it).

Each field carries its help text and allowed values (:func:`opt`) beside its definition;
each section checks its own fields (:meth:`Section.check`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, ClassVar


def opt(default, help: str, choices=None):
    """A config field: its default, and the help text (and allowed values) of its flag."""
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices})


def need_for(cfg) -> Callable:
    """The ``need(condition, field, allowed)`` of ``cfg``'s checks: a ValueError naming
    ``field``, its value in ``cfg`` and what it allows, unless ``condition`` holds."""
    def need(cond, name, allowed):
        if not cond:
            raise ValueError(f"config field {name!r} = {getattr(cfg, name)!r}: "
                             f"allowed {allowed}")
    return need


class Section:
    """Base of a config section: a frozen dataclass of :func:`opt` fields, its name
    (``SECTION``: its key in ``config.yaml``, its group in ``--help``), what it
    configures and which modules read it (``ABOUT``: that group's description), and the
    rules of its fields (:meth:`check`)."""

    SECTION: ClassVar[str] = ""
    ABOUT: ClassVar[str] = ""

    def check(self, need: Callable) -> None:
        """Call ``need(condition, field, allowed)`` (:func:`need_for`) for each rule of
        the section's fields."""

    def validate(self):
        """The config itself if every field holds an allowed value, else a ValueError
        naming the first field that does not, its value and what it allows: the
        :meth:`check` of every class it is made of, in the order of its fields, then
        its own."""
        need = need_for(self)
        for cls in reversed(type(self).__mro__):
            if "check" in vars(cls):
                vars(cls)["check"](self, need)
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The names of the section's own fields (not those of its base classes)."""
        inherited = {f.name for b in cls.__bases__ if dataclasses.is_dataclass(b)
                     for f in fields(b)}
        return tuple(f.name for f in fields(cls) if f.name not in inherited)


@dataclass(frozen=True)
class NetworkSection(Section):
    """The leg modules and the CPG: genome capacity (:mod:`neuroevo.core.network`) and
    the seed networks' CPG (:mod:`neuroevo.simulation.modules`, :mod:`neuroevo.core.cpg`)."""

    SECTION = "network"
    ABOUT = "the leg modules and the CPG (neuroevo.simulation.modules, neuroevo.core.cpg)"

    max_hidden: int = opt(3, "evolvable hidden neurons per leg module (0 .. 64)")
    cpg_freq_hz: float = opt(3.0, "initial CPG frequency, Hz (the paper: 2.2; in this model "
                             "speed rises with it; 0.2 .. 10)")
    cpg_alpha: float = opt(1.05, "SO(2) oscillator gain, (1, 1.3]")
    init_controller: str = opt("", "start evolution from this controller's modules instead of "
                               "the seed modules (a neuroevo-controller/1 file: evolved, or "
                               "tuned with tied legs; its CPG ring replaces cpg_freq_hz and "
                               "cpg_alpha; empty: the seed modules)")

    def check(self, need) -> None:
        need(0 <= self.max_hidden <= 64, "max_hidden", "0 .. 64")
        need(not self.init_controller or Path(self.init_controller).is_file(),
             "init_controller", f"an existing controller file (got {self.init_controller!r})")
        need(0.2 <= self.cpg_freq_hz <= 10, "cpg_freq_hz", "0.2 .. 10 Hz")
        need(1.0 < self.cpg_alpha <= 1.3, "cpg_alpha", "(1, 1.3]")
