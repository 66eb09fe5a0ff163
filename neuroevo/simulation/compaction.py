"""A population rollout that simulates the live rows only (MJX, inside a jitted program).

A generation's device program has a static batch: every slot of every population gets
its rows, and ENS3's populations leave 25-35 % of the slots empty, whose rows are
simulated for nothing. :func:`compacted` gathers the rows where ``slot_mask`` holds,
live first in their order, into a batch of ``capacity`` rows and runs the rollout on it;
the rows beyond ``capacity``, when more are live, run in a second batch of the remaining
``P - capacity`` rows, inside a ``lax.cond`` that skips it otherwise. The results are
put back in the rows' order; a row that is not live reports zeros in every field, and
``rollout.mask_slots`` makes it a skipped slot as the C backend reports one.

Each row's episode depends only on its network, its key and the ranges, so a live row
gets the full batch's result, up to float rounding: XLA's CPU math can round a row's
transcendental functions by its place in the vectorised batch (tests/test_backends.py:
the same bits at 8 rows; tests/test_engine.py: a run's log within 1e-6 relative).
Capacity 1 (the config's default) simulates every row.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from neuroevo.simulation import rollout

__all__ = ["compacted", "capacity_rows"]


def capacity_rows(share: float, rows: int, multiple: int = 1) -> int:
    """The rows of the first batch for ``share`` (0 < share <= 1) of ``rows``: rounded up
    to a multiple of ``multiple`` (the devices a sharded batch is split over; ``rows`` is
    one), at most ``rows``."""
    if not 0.0 < share <= 1.0:
        raise ValueError(f"rollout capacity share {share}: allowed (0, 1]")
    m = max(1, int(multiple))
    return min(int(rows), -(-int(round(share * rows)) // m) * m or m)


def compacted(rollout_fn: Callable, share: float, multiple: int = 1) -> Callable:
    """``fn(genomes, keys, alpha, randomization=None, *, slot_mask) -> RolloutResult``:
    ``rollout_fn`` (``rollout.make_rollout``'s, traceable) on the live rows of (P, ...)
    ``genomes`` and (P, 2) per-row ``keys``, in batches of ``capacity_rows(share, P,
    multiple)`` rows and the rest (module docstring; with a rollout sharded over devices,
    ``multiple`` is their count and P a multiple of it). ``share`` 1: the plain rollout,
    masked."""
    def fn(genomes, keys, alpha, randomization=None, *, slot_mask):
        keys = jnp.asarray(keys)
        p = keys.shape[0]
        mask = jnp.asarray(slot_mask, bool)
        c = capacity_rows(share, p, multiple)
        if c == p:
            return _live_only(rollout_fn(genomes, keys, alpha, randomization), mask)
        order = jnp.argsort(~mask, stable=True)        # live rows first, in row order

        def run(idx):
            return rollout_fn(jax.tree.map(lambda x: x[idx], genomes), keys[idx], alpha,
                              randomization)

        head = run(order[:c])
        rest = order[c:]

        def skipped(_):          # the tail's results had it not run: zeros of its rows
            return jax.tree.map(lambda h: jnp.zeros((p - c,) + h.shape[1:], h.dtype), head)
        tail = jax.lax.cond(jnp.sum(mask) > c, run, skipped, rest)
        res = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), head, tail)
        back = jnp.argsort(order)                       # row i's place in ``order``
        return _live_only(jax.tree.map(lambda x: x[back], res), mask)

    fn.share = float(share)
    return fn


def _live_only(res, mask):
    """``res`` with every field 0 in the rows where ``mask`` is False, then skipped slots
    (``rollout.mask_slots``)."""
    def zero(x):
        m = mask.reshape(mask.shape + (1,) * (x.ndim - 1))
        return jnp.where(m, x, jnp.zeros_like(x))
    return rollout.mask_slots(jax.tree.map(zero, res), mask)
