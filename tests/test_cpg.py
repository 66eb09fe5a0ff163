"""SO(2) CPG (ENS3.md section 5): phi by root finding, the 4-neuron ring, the kick."""
import math

import numpy as np
import pytest

from neuroevo.core import cpg

# ENS3.md section 5 table: (f_u, f, phi at alpha -> 1, phi at alpha = 1.05)
TABLE = [
    (100.0, 2.2, 0.13823, 0.13963),
    (100.0, 1.8, 0.11310, 0.11482),
    (125.0, 2.2, 0.11058, 0.11235),
    (125.0, 1.8, 0.09048, 0.09262),
    (50.0, 2.2, 0.27646, 0.27711),
]


def two_neuron(phi, alpha, o0, n):
    """Reference: the 2-neuron SO(2) map o(t+1) = tanh(W o(t)), (n, 2)."""
    w = alpha * np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    o = np.array(o0, np.float64)
    out = np.empty((n, 2))
    for t in range(n):
        o = np.tanh(w @ o)
        out[t] = o
    return out


def frequency_by_crossings(x, update_hz):
    """Mean frequency from linearly interpolated upward zero crossings of x (T,)."""
    i = np.where((x[:-1] < 0) & (x[1:] >= 0))[0]
    t = i + x[i] / (x[i] - x[i + 1])
    return update_hz * (len(t) - 1) / (t[-1] - t[0]), t


@pytest.mark.parametrize("fu,f,phi1,phi105", TABLE)
def test_so2_phi_reference_values(fu, f, phi1, phi105):
    phi = cpg.so2_phi(f, fu, 1.05)
    assert abs(phi - phi105) < 2e-5  # the table is rounded to 5 digits
    # alpha -> 1: the linear value 2 pi f / f_u
    assert abs(phi1 - 2 * math.pi * f / fu) < 1e-5
    assert abs(cpg.so2_phi(f, fu, 1.001) - phi1) < 2e-4


def test_so2_phi_gives_the_frequency_when_simulated():
    for alpha in (1.02, 1.05, 1.2):
        for f in (1.8, 2.2, 5.0):
            phi = cpg.so2_phi(f, 125.0, alpha)
            o = two_neuron(phi, alpha, (0.3, 0.0), 6000)
            got, _ = frequency_by_crossings(o[1000:, 0], 125.0)
            assert abs(got / f - 1) < 1e-3, (alpha, f, got)
            assert abs(cpg.so2_frequency(phi, 125.0, alpha) / f - 1) < 1e-6


def test_so2_phi_monotone_in_frequency_and_alpha():
    phis = [cpg.so2_phi(f, 125.0, 1.05) for f in (1.0, 1.8, 2.2, 3.0, 10.0, 40.0)]
    assert np.all(np.diff(phis) > 0)
    alphas = [cpg.so2_phi(2.2, 125.0, a) for a in (1.01, 1.05, 1.1, 1.3)]
    assert np.all(np.diff(alphas) > 0)  # tanh slows the rotation: larger alpha, larger phi


@pytest.mark.parametrize("kw,word", [
    (dict(freq_hz=0.0, update_hz=125.0), "freq_hz"),
    (dict(freq_hz=-1.0, update_hz=125.0), "freq_hz"),
    (dict(freq_hz=62.5, update_hz=125.0), "freq_hz"),
    (dict(freq_hz=float("nan"), update_hz=125.0), "freq_hz"),
    (dict(freq_hz=2.2, update_hz=0.0), "update_hz"),
    (dict(freq_hz=2.2, update_hz=125.0, alpha=1.0), "alpha"),
    (dict(freq_hz=2.2, update_hz=125.0, alpha=0.9), "alpha"),
    (dict(freq_hz=2.2, update_hz=125.0, alpha=1.5), "alpha"),
])
def test_so2_phi_validation(kw, word):
    with pytest.raises(ValueError, match=word):
        cpg.so2_phi(**kw)
    with pytest.raises(ValueError, match=word):
        cpg.ring_weights(**kw)


def test_validation_message_names_range():
    with pytest.raises(ValueError, match=r"\(0, 62\.5\)"):
        cpg.so2_phi(70.0, 125.0)
    with pytest.raises(ValueError, match=r"\(1, 1\.3\]"):
        cpg.so2_phi(2.2, 125.0, 2.0)


def test_ring_weights_circulant_formula():
    alpha = 1.05
    phi = cpg.so2_phi(2.2, 125.0, alpha)
    w = cpg.ring_weights(2.2, 125.0, alpha)
    assert w.shape == (4, 4) and w.dtype == np.float32
    a = 0.5 * alpha * np.array([math.cos(phi), math.sin(phi), -math.cos(phi), -math.sin(phi)])
    for i in range(4):
        for j in range(4):
            assert w[i, j] == pytest.approx(a[(j - i) % 4], abs=1e-7)
    # circulant: each row is the previous one rotated right by one
    for i in range(1, 4):
        np.testing.assert_array_equal(w[i], np.roll(w[i - 1], 1))


def test_ring_equals_two_neuron_map_on_invariant_subspace():
    alpha = 1.05
    phi = cpg.so2_phi(2.2, 125.0, alpha)
    w = cpg.ring_weights(2.2, 125.0, alpha).astype(np.float64)
    k = cpg.kick().astype(np.float64)
    np.testing.assert_allclose(k[2:], -k[:2])  # kick in the (x, y, -x, -y) subspace
    a = k.copy()  # activations; eq. 1: a(t+1) = W tanh(a(t))
    ref = two_neuron(phi, alpha, np.tanh(k[:2]), 400)
    for t in range(400):
        a = w @ np.tanh(a)
        o = np.tanh(a)
        np.testing.assert_allclose(o[2:], -o[:2], atol=1e-12)
        # o(t+1) of the ring is tanh(W o(t)): the 2-neuron map started from tanh(kick)
        np.testing.assert_allclose(o[:2], ref[t], atol=1e-6)


def test_ring_frequency_and_quarter_phase():
    w = cpg.ring_weights(2.2, 125.0, 1.05).astype(np.float64)
    a = cpg.kick().astype(np.float64)
    out = np.empty((8000, 4))
    for t in range(8000):
        a = w @ np.tanh(a)
        out[t] = np.tanh(a)
    amp = np.abs(out[2000:]).max(axis=0)
    np.testing.assert_allclose(amp, 2 * math.sqrt(0.05 / 1.05), rtol=0.15)
    f, t0 = frequency_by_crossings(out[2000:, 0], 125.0)
    assert abs(f / 2.2 - 1) < 1e-3
    period = 125.0 / f
    for k in range(1, 4):
        _, tk = frequency_by_crossings(out[2000:, k], 125.0)
        # output k leads output 0 by k quarter periods
        lag = ((t0[5] - tk) % period)
        d = np.min(np.abs(lag - k * period / 4))
        assert d < 0.01 * period


def test_zero_state_is_fixed_point_kick_starts():
    w = cpg.ring_weights(2.2, 125.0, 1.05)
    a = np.zeros(4)
    for _ in range(100):
        a = w @ np.tanh(a)
    assert np.all(a == 0)
    assert np.any(cpg.kick() != 0)
    np.testing.assert_allclose(cpg.kick(0.2), [0.2, 0.0, -0.2, 0.0])
