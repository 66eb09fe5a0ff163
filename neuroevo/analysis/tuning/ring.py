"""The CPG ring of a controller: read it, rebuild it at other frequencies.

* :func:`ring_of`: the ring (neurons ``roles.cpg`` of :class:`neuroevo.core.controller.Roles`)
  of a weight matrix: alpha, phi and frequency (circulant weights, :mod:`neuroevo.core.cpg`).
* :func:`ring_info`: the same for a controller file (roles from its neuron names).
* :func:`_ring_batch`: (P, 4, 4) ring weights for a batch of frequencies (the ``freq``
  group of :class:`neuroevo.analysis.tuning.space.ParamSpace`).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from neuroevo.core import cpg, export

__all__ = ["ring_of", "ring_info"]

_PHI_GRID_STEP = 0.25


def ring_of(weights, cpg_mask, update_hz: float) -> dict | None:
    """The CPG ring of ``weights`` (N, N) [to, from], its neurons ``cpg_mask`` (N,) in
    neuron order: ``{"index", "alpha", "phi", "freq_hz"}``, or None (not 4 neurons).

    alpha and phi from the circulant weights ``W[i, j] = a[(j - i) mod 4]``, ``a = 1/2
    (alpha cos phi, alpha sin phi, ...)``; the frequency is measured by simulating the
    2-neuron map (:func:`cpg.so2_frequency`, biases and feedback ignored).
    """
    idx = np.flatnonzero(cpg_mask)
    if len(idx) != 4:
        return None
    a0, a1 = float(weights[idx[0], idx[0]]), float(weights[idx[0], idx[1]])
    alpha, phi = 2.0 * math.hypot(a0, a1), math.atan2(a1, a0)
    oscillates = 1.0 < alpha <= cpg.ALPHA_MAX and phi > 0   # else freq_hz None
    f = cpg.so2_frequency(phi, update_hz, alpha) if oscillates else None
    return {"index": idx, "alpha": alpha, "phi": phi, "freq_hz": f}


def ring_info(ctrl) -> dict | None:
    """:func:`ring_of` a controller (Controller / dict / path; ring ``CPG5``..``CPG8``)."""
    c = export.as_controller(ctrl)
    return ring_of(c.weights, c.roles.cpg, c.update_hz)


@functools.lru_cache(maxsize=16)
def _phi_table(update_hz: float, alpha: float, lo: float, hi: float):
    grid = np.arange(lo, hi + 1e-9, _PHI_GRID_STEP)
    if grid[-1] < hi - 1e-9:
        grid = np.r_[grid, hi]
    return grid, np.array([cpg.so2_phi(float(f), update_hz, alpha) for f in grid])


def _ring_batch(freqs, update_hz, alpha, bounds, anchor=None) -> np.ndarray:
    """(P, 4, 4) ring weights for frequencies ``freqs``: phi linearly interpolated in a
    table of exact :func:`cpg.so2_phi` values every 0.25 Hz (error < 1e-5 rad);
    ``anchor=(f0, phi0)`` shifts the table so that ``f0`` maps exactly to ``phi0`` (the
    controller's own ring at theta = 0)."""
    grid, phis = _phi_table(float(update_hz), round(float(alpha), 6),
                            float(bounds[0]), float(bounds[1]))
    phi = np.interp(np.asarray(freqs, np.float64), grid, phis)
    if anchor is not None:
        phi = phi + (anchor[1] - np.interp(anchor[0], grid, phis))
    a = 0.5 * alpha * np.stack([np.cos(phi), np.sin(phi), -np.cos(phi), -np.sin(phi)], -1)
    return cpg._circulant(a)
