"""Orbax checkpoints of a run: atomic, the last few kept, corrupt ones skipped.

Orbax writes each step into a temporary folder and renames it when complete, so a kill
mid-write never leaves a half checkpoint under a step name. If the latest checkpoint
still cannot be read (disk trouble, a hand edit), :func:`restore_latest` reports it and
falls back to the previous one.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import jax
import orbax.checkpoint as ocp

def manager(directory, keep: int = 3) -> ocp.CheckpointManager:
    opts = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                        enable_async_checkpointing=False)
    return ocp.CheckpointManager(Path(directory).absolute(), options=opts)


def save(mgr: ocp.CheckpointManager, step: int, state, meta: dict) -> None:
    """Save the pytree ``state`` (arrays) and the JSON-able ``meta`` at ``step``."""
    mgr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                           meta=ocp.args.JsonSave(meta)), force=True)
    mgr.wait_until_finished()


def restore_latest(mgr: ocp.CheckpointManager, like, warn=print):
    """Restore the newest readable checkpoint; returns ``(step, state, meta)`` or None.

    ``like`` is a pytree with the structure, shapes and dtypes of the saved state.
    A checkpoint that fails to restore is reported through ``warn`` and skipped.
    """
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    bad = []
    found = None
    for step in sorted(mgr.all_steps(), reverse=True):
        try:
            out = mgr.restore(step, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()))
            found = step, out["state"], out["meta"]
            break
        except Exception as e:  # noqa: BLE001 - any failure means "not usable"
            warn(f"checkpoint at step {step} in {mgr.directory} is unreadable "
                 f"({type(e).__name__}: {str(e)[:200]}); trying the previous one")
            bad.append(step)
    # Move unreadable checkpoints aside (kept for inspection, never deleted) so that the
    # resumed run can write those steps again.
    root = Path(str(mgr.directory))
    for step in bad:
        dest = root.parent / f"{root.name}_unreadable" / f"{step}-{int(time.time())}"
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(root / str(step)), str(dest))
        warn(f"moved unreadable checkpoint {step} to {dest}")
    if bad:
        mgr.reload()
    return found
