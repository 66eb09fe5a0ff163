"""The SO(2) central pattern generator (ENS3.md section 5; paper ref. [17]).

Two-neuron SO(2) oscillator (Pasemann, Hild, Zahedi 2003), no bias::

    o(t+1) = tanh(W o(t)),   W = alpha * [[cos phi,  sin phi],
                                          [-sin phi, cos phi]],   alpha slightly > 1

For ``alpha -> 1`` the outputs are two sinusoids 90 deg apart of frequency
``f = phi * f_u / (2 pi)`` (``f_u`` the update rate); for ``alpha > 1`` the tanh slows
the rotation, so the exact ``phi`` for a wanted ``f`` is found numerically
(:func:`so2_phi`).

The four CPG outputs of the paper (neurons 5-8) come from a 4-neuron circulant ring
(:func:`ring_weights`)::

    W_ij = a[(j - i) mod 4],  a = 1/2 (alpha cos phi, alpha sin phi,
                                         -alpha cos phi, -alpha sin phi)

which keeps the subspace ``(x, y, -x, -y)`` invariant and equals the 2-neuron map there:
``o_3 = -o_1``, ``o_4 = -o_2`` (1-based), four outputs exactly 90 deg apart.
Phase order: with this ``W`` the state rotates clockwise, so output ``k+1`` *leads*
output ``k`` by 90 deg (0-based ``o_k ~ cos(omega t + k pi / 2)``); the peaks occur in
the order 3, 2, 1, 0.

In the robot network the ring's neurons update with eq. 1 through
:func:`neuroevo.core.controller.update` like every other neuron (activation ``a``, output
``tanh(a)``, which is the same map written in activations); their biases are evolvable
(paper Table 1), the ring weights are STATIC. The zero state is a fixed point, so the
ring starts from :func:`kick`.

All functions here are host-side numpy (they build constants for the genome).
"""
from __future__ import annotations

import functools
import math

import numpy as np

#: Largest alpha accepted. The oscillation dies above a critical alpha (about 1.36 for
#: phi ~ 0.11, ENS3.md section 5); we stay well below it.
ALPHA_MAX = 1.3

__all__ = ["so2_phi", "so2_frequency", "ring_weights", "kick", "ALPHA_MAX"]


def _check_alpha(alpha) -> float:
    alpha = float(alpha)
    if not (1.0 < alpha <= ALPHA_MAX) or not math.isfinite(alpha):
        raise ValueError(
            f"alpha must be in the range (1, {ALPHA_MAX}] (SO(2) gain slightly above 1), "
            f"got {alpha!r}")
    return alpha


def _check_rates(freq_hz, update_hz) -> tuple[float, float]:
    update_hz = float(update_hz)
    if not (update_hz > 0.0) or not math.isfinite(update_hz):
        raise ValueError(f"update_hz must be a positive finite rate in Hz, got {update_hz!r}")
    freq_hz = float(freq_hz)
    if not (0.0 < freq_hz < update_hz / 2.0) or not math.isfinite(freq_hz):
        raise ValueError(
            f"freq_hz must be in the range (0, update_hz/2) = (0, {update_hz / 2.0:g}) Hz "
            f"(Nyquist limit of the {update_hz:g} Hz update), got {freq_hz!r}")
    return freq_hz, update_hz


def _rotation(phi: float, alpha: float, n_measure: int) -> tuple[float, float]:
    """Mean rotation per step (rad) of the 2-neuron map, and the final amplitude.

    The map is iterated from a point near the limit cycle for a transient, then the
    signed angle between consecutive states is summed over ``n_measure`` steps (each
    step turns by less than pi, so the sum is the unwrapped angle).
    """
    c, s = alpha * math.cos(phi), alpha * math.sin(phi)
    r0 = min(0.9, 2.0 * math.sqrt((alpha - 1.0) / alpha))
    x, y = r0, 0.0
    tanh = math.tanh
    # Radial convergence to the invariant curve goes roughly like (1 - 2 (alpha-1))^t.
    for _ in range(int(min(20000, max(500, math.ceil(12.0 / (alpha - 1.0)))))):
        x, y = tanh(c * x + s * y), tanh(-s * x + c * y)
    total = 0.0
    atan2 = math.atan2
    for _ in range(n_measure):
        nx, ny = tanh(c * x + s * y), tanh(-s * x + c * y)
        # clockwise rotation -> positive increments
        total += atan2(x * ny - y * nx, x * nx + y * ny)
        x, y = nx, ny
    return -total / n_measure, math.hypot(x, y)


def so2_frequency(phi: float, update_hz: float, alpha: float = 1.05,
                  n_measure: int = 20000) -> float:
    """Oscillation frequency (Hz) of the 2-neuron SO(2) map for rotation angle ``phi``.

    Measured by simulating the map (mean rotation per update times ``update_hz / 2 pi``).
    Returns 0.0 when the map does not oscillate (amplitude decayed or locked).
    """
    alpha = _check_alpha(alpha)
    rho, amp = _rotation(float(phi), alpha, int(n_measure))
    if amp < 1e-6:
        return 0.0
    return abs(rho) * float(update_hz) / (2.0 * math.pi)


@functools.lru_cache(maxsize=256)
def _so2_phi_cached(freq_hz: float, update_hz: float, alpha: float) -> float:
    target = freq_hz / update_hz  # cycles per update

    # measure over at least ~50 periods
    n_measure = int(min(400000, max(20000, math.ceil(50.0 / target))))

    def g(phi):  # measured cycles per update minus target
        return so2_frequency(phi, 1.0, alpha, n_measure) - target

    phi0 = 2.0 * math.pi * target  # the alpha -> 1 value
    # (exactly at pi the map is a sign flip and the measured angle is ambiguous)
    hi_max = math.pi - 1e-3
    lo, hi = 0.5 * phi0, min(2.0 * phi0, hi_max)
    g_lo, g_hi = g(lo), g(hi)
    while g_lo > 0.0 and lo > 1e-9:
        lo *= 0.5
        g_lo = g(lo)
    if g_hi < 0.0 and hi < hi_max:
        hi = hi_max
        g_hi = g(hi)
    if not (g_lo <= 0.0 <= g_hi):
        raise ValueError(
            f"could not bracket phi for freq_hz={freq_hz:g} at update_hz={update_hz:g}, "
            f"alpha={alpha:g}")
    # Illinois (modified regula falsi): bracketing, superlinear.
    side = 0
    phi = lo
    for _ in range(100):
        phi = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
        gp = g(phi)
        if abs(gp) < 1e-10 * target or hi - lo < 1e-12:
            break
        if gp > 0.0:
            hi, g_hi = phi, gp
            if side == 1:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = phi, gp
            if side == -1:
                g_hi *= 0.5
            side = -1
    if so2_frequency(phi, 1.0, alpha, n_measure) <= 0.0:
        raise ValueError(
            f"the SO(2) map does not oscillate at freq_hz={freq_hz:g}, "
            f"update_hz={update_hz:g}, alpha={alpha:g} (phi={phi:.5f})")
    return phi


def so2_phi(freq_hz: float, update_hz: float, alpha: float = 1.05) -> float:
    """Rotation angle ``phi`` (rad) of the SO(2) map that oscillates at ``freq_hz``.

    Args:
      freq_hz: wanted oscillation frequency, 0 < freq_hz < update_hz / 2 (Hz).
      update_hz: network update rate f_u (Hz), 125 for the ERS-7 (8 ms frames).
      alpha: SO(2) gain, in (1, ALPHA_MAX].

    Root finding (Illinois regula falsi) on the frequency measured by simulating
    ``o(t+1) = tanh(W o(t))`` (:func:`so2_frequency`). Reference values (ENS3.md 5):
    125 Hz / 2.2 Hz / alpha 1.05 -> 0.11235; 1.8 Hz -> 0.09262; 100 Hz / 2.2 Hz -> 0.13963.
    Results are cached.

    Below a locking threshold (phi ~ 0.017 at alpha 1.05) the map has stable fixed
    points and does not oscillate; just above it the oscillation is a slow, strongly
    non-sinusoidal relaxation. For the usual 1-3 Hz at 50-125 Hz the map is far from
    that regime and the outputs are near-sinusoidal.

    Raises:
      ValueError: for arguments out of range, or when the map does not oscillate.
    """
    return _so2_phi_cached(*_check_rates(freq_hz, update_hz), _check_alpha(alpha))


def ring_weights(freq_hz: float, update_hz: float, alpha: float = 1.05) -> np.ndarray:
    """The 4-neuron circulant SO(2) ring, (4, 4) float32, ``W[i, j]`` from j to i.

    ``W[i, j] = a[(j - i) mod 4]``, ``a = 1/2 (alpha cos phi, alpha sin phi,
    -alpha cos phi, -alpha sin phi)`` with ``phi = so2_phi(freq_hz, update_hz, alpha)``
    (ENS3.md section 5). On the invariant subspace ``(x, y, -x, -y)`` this is the 2-neuron
    SO(2) map, so the four outputs are sinusoids 90 deg apart at ``freq_hz``.
    """
    phi = so2_phi(freq_hz, update_hz, alpha)
    alpha = float(alpha)
    a = 0.5 * alpha * np.array(
        [math.cos(phi), math.sin(phi), -math.cos(phi), -math.sin(phi)], np.float64)
    return _circulant(a)


def _circulant(a) -> np.ndarray:
    """``W[..., i, j] = a[..., (j - i) mod 4]`` as float32: the ring of coefficients ``a``
    (4,), or a batch of rings (P, 4) -> (P, 4, 4)."""
    return a[..., (np.arange(4)[None, :] - np.arange(4)[:, None]) % 4].astype(np.float32)


def kick(amplitude: float = 0.1) -> np.ndarray:
    """Initial activation of the ring, (4,) float32: ``(amplitude, 0, -amplitude, 0)``.

    The zero state is a fixed point of the ring; this start lies in the invariant
    subspace ``(x, y, -x, -y)``, so the outputs stay exactly 90 deg apart while the
    amplitude grows to the limit cycle (about 30 updates for alpha = 1.05).
    """
    a = float(amplitude)
    return np.array([a, 0.0, -a, 0.0], np.float32)
