"""Spreading codes: the correlation properties that define m-sequences, Kasami and Gold sets.

Correlations are computed here directly (circulant products), not with the module's helper.
"""
import numpy as np
import pytest
from pydantic import ValidationError

from qadasim.signal.codes import (
    bipolar,
    code_set,
    correlation_bound,
    decimate,
    gold_set,
    kasami_set,
    m_sequence,
    primitive_polynomial,
)
from qadasim.config import CodeSettings


def circ_corr(a, b):
    """θ(τ) = Σ_n a[n] b[n+τ] for all τ, directly (N×N circulant)."""
    N = len(a)
    idx = (np.arange(N)[:, None] + np.arange(N)[None, :]) % N      # [τ, n] → n + τ
    return (b[idx] * a[None, :]).sum(1)


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10])
def test_m_sequence_period_balance_and_two_valued_autocorrelation(n):
    u = m_sequence(n)
    N = 2 ** n - 1
    assert u.shape == (N,)
    assert u.sum() == 2 ** (n - 1)                     # balance: one more 1 than 0
    c = bipolar(u).astype(np.int64)
    th = circ_corr(c, c)
    assert th[0] == N and np.all(th[1:] == -1)         # ideal two-valued autocorrelation
    # the recurrence of the found primitive polynomial holds on the whole period
    taps = primitive_polynomial(n)
    coef = [(taps >> i) & 1 for i in range(n)]
    ext = np.concatenate([u, u[:n]])
    rec = np.array([np.bitwise_xor.reduce([coef[i] & ext[t + i] for i in range(n)]) for t in range(N)])
    assert np.array_equal(rec, ext[n:n + N])


@pytest.mark.parametrize("N", [63, 255, 1023])
def test_kasami_small_set_three_valued(N):
    n = int(np.log2(N + 1))
    K = kasami_set(N)
    assert K.shape == (2 ** (n // 2), N)
    c = bipolar(K).astype(np.int64)
    t = 2 ** (n // 2)
    allowed = {-1, -(t + 1), t - 1}
    pairs = [(i, j) for i in range(len(c)) for j in range(i, len(c))]
    if N == 1023:                                      # keep the test fast: every auto, a band of cross
        pairs = [(i, i) for i in range(len(c))] + [(i, (i + d) % len(c)) for i in range(len(c)) for d in (1, 5)]
    for i, j in pairs:
        th = circ_corr(c[i], c[j])
        vals = set(np.unique(th[1:] if i == j else th).tolist())
        assert vals <= allowed, (i, j, vals)
        if i == j:
            assert th[0] == N
    assert correlation_bound("kasami", N) == t + 1
    assert len({row.tobytes() for row in K}) == len(K)  # all distinct


@pytest.mark.parametrize("N", [31, 63, 127])
def test_gold_set_three_valued(N):
    n = int(np.log2(N + 1))
    G = gold_set(N)
    assert G.shape == (N + 2, N)
    tn = 1 + 2 ** ((n + 2) // 2)
    allowed = {-1, -tn, tn - 2}
    c = bipolar(G).astype(np.int64)
    rng = np.random.default_rng(0)
    sel = np.unique(np.concatenate([[0, 1, 2], rng.choice(len(c), 12, replace=False)]))
    for i in sel:
        for j in sel:
            th = circ_corr(c[i], c[j])
            vals = set(np.unique(th[1:] if i == j else th).tolist())
            assert vals <= allowed, (i, j, vals)
    assert correlation_bound("gold", N) == tn


def test_decimation_and_code_set_dispatch():
    u = m_sequence(8)
    assert np.array_equal(decimate(u, 1), u)
    w = decimate(u, 17)                                # Kasami decimation: period 2^4 − 1 = 15
    assert np.array_equal(w, np.roll(w, 15))
    assert code_set("kasami", 255) is kasami_set(255)
    with pytest.raises(ValueError):
        kasami_set(127)
    with pytest.raises(ValueError):
        gold_set(255)


def test_code_settings_reject_impossible_sets():
    with pytest.raises(ValidationError):
        CodeSettings(family="kasami", length=127)
    with pytest.raises(ValidationError):
        CodeSettings(family="gold", length=255)
    assert CodeSettings(family="gold", length=63).length == 63
