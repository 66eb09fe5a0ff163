"""Run-time adjustable settings, as ISEE allowed: a small YAML file in the run folder.

``<run_dir>/settings.yaml`` is read between generations. Example::

    alpha: 0.8             # eq. 2 weight of direction changes
    cost_synapse: 1.0      # all populations
    hind.sigma_w: 0.3      # one population's variation parameter
    coord.p_w: 0.5

Keys are ``alpha`` or a field of ``selection.SelectionParams`` /
``variation.VariationParams``, optionally prefixed by a population name (``fore``,
``hind``, ``coord``) and a dot. The values become traced arrays of the run's parameters
(``RunState.params``, apart from the evolution state),
so a change never recompiles. A bad file or value is reported (file, key, allowed range)
and the previous values are kept.
"""
from __future__ import annotations

import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import yaml

from neuroevo.evolution import selection, variation

SETTINGS_FILE = "settings.yaml"


class SettingsError(ValueError):
    pass


def parse_settings(path, populations) -> dict:
    """Read and validate the settings file; returns ``{(pop or None, field): value}``.

    Raises :class:`SettingsError` naming the file, the key and the allowed values.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise SettingsError(f"{path}: cannot read settings: {e}") from e
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise SettingsError(f"{path}: expected a mapping 'key: value', got {type(data).__name__}")
    fields_ok = set(selection.SelectionParams._fields) | set(variation.VariationParams._fields)
    out = {}
    for key, value in data.items():
        key = str(key)
        number = (not isinstance(value, bool) and isinstance(value, (int, float))
                  and math.isfinite(value))
        if key == "alpha":
            if not number or value < 0:
                raise SettingsError(f"{path}: 'alpha' must be a finite number >= 0, got "
                                    f"{value!r}")
            out[(None, "alpha")] = float(value)
            continue
        pop, _, field = key.rpartition(".")
        if pop and pop not in populations:
            raise SettingsError(f"{path}: {key!r}: unknown population {pop!r}; "
                                f"allowed {sorted(populations)}")
        if field not in fields_ok:
            raise SettingsError(f"{path}: unknown setting {key!r}; allowed: 'alpha' or "
                                f"[population.]one of {sorted(fields_ok)}")
        if not number:
            raise SettingsError(f"{path}: {key!r} must be a finite number, got {value!r}")
        try:    # the library's own host-side validators
            if field in selection.SelectionParams._fields:
                selection.default_selection_params(**{field: value})
            else:
                variation.default_variation_params(**{field: value})
        except ValueError as e:
            raise SettingsError(f"{path}: {key!r}: {e}") from e
        out[(pop or None, field)] = value
    return out


def apply_settings(params, alpha, parsed: dict):
    """Return (params, alpha) with the parsed settings applied.

    ``params``: a ``coevolution.Params`` (dicts of ``VariationParams`` /
    ``SelectionParams`` keyed by population); values keep their dtype and shape (the
    run's params have a leading island axis: every island gets the value), so nothing
    recompiles.
    """
    var, sel = dict(params.variation), dict(params.selection)
    for (pop, field), value in parsed.items():
        if field == "alpha":
            alpha = jnp.asarray(value, jnp.float32)
            continue
        for name in [pop] if pop else list(var):
            group = sel if field in sel[name]._fields else var
            old = getattr(group[name], field)
            group[name] = group[name]._replace(
                **{field: jnp.full(jnp.shape(old), value, jnp.asarray(old).dtype)})
    return params._replace(variation=var, selection=sel), alpha


def write_template(run_dir, alpha, params) -> Path:
    """Write a commented ``settings.yaml`` with the current values (if none exists)."""
    path = Path(run_dir) / SETTINGS_FILE
    if path.exists():
        return path
    lines = ["# Run-time settings, read between generations (see neuroevo/evolution/settings.py).",
             "# Uncomment and edit; a bad value is reported and the old value kept.",
             f"# alpha: {float(alpha)}"]
    for name in params.variation:
        for group in (params.selection[name], params.variation[name]):   # (of island 0)
            lines += [f"# {name}.{f}: {float(np.ravel(np.asarray(v))[0])}"
                      for f, v in zip(group._fields, group)]
    path.write_text("\n".join(lines) + "\n")
    return path
