"""The rates' statistics, checked against independent identities: a Clopper-Pearson bound is
where a binomial tail (scipy.stats.binom, not the beta quantiles the code uses) equals
alpha/2; Hoeffding's count is the first n whose bound 2 exp(-2 n eps^2) reaches delta."""

import math

import numpy as np
import pytest
from scipy.stats import binom

from ehaarm import EhaarmError
from ehaarm._studies._robustness._stats import clopper_pearson, hoeffding_samples, lower_bound, rate


@pytest.mark.parametrize("k,n", [(1, 10), (5, 10), (9, 10), (37, 1024), (900, 1023), (3, 7)])
@pytest.mark.parametrize("conf", [0.9, 0.95, 0.99])
def test_clopper_pearson_inverts_the_binomial_tails(k, n, conf):
    lo, hi = clopper_pearson(k, n, conf)
    a = (1 - conf) / 2
    assert 0 < lo < k / n < hi < 1
    assert binom.cdf(k, n, hi) == pytest.approx(a, rel=1e-7)  # P(X <= k | hi) = alpha/2
    assert binom.sf(k - 1, n, lo) == pytest.approx(a, rel=1e-7)  # P(X >= k | lo) = alpha/2


def test_clopper_pearson_edges():
    lo, hi = clopper_pearson(0, 10, 0.95)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 10)) and round(hi, 4) == 0.3085
    lo, hi = clopper_pearson(10, 10, 0.95)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 10))
    assert clopper_pearson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        clopper_pearson(11, 10)
    with pytest.raises(EhaarmError, match="in \\(0, 1\\)"):
        clopper_pearson(1, 10, 1.5)


@pytest.mark.parametrize("k,n", [(1, 10), (95, 100), (100, 100), (255, 256)])
def test_one_sided_lower_bound(k, n):
    lb = lower_bound(k, n, 0.99)
    assert binom.sf(k - 1, n, lb) == pytest.approx(0.01, rel=1e-7)
    assert lower_bound(0, n, 0.99) == 0.0


def test_hoeffding_sample_count():
    assert hoeffding_samples(0.05, 0.99) == 1060
    for eps, c in [(0.05, 0.99), (0.01, 0.95), (0.1, 0.9), (0.02, 0.999)]:
        n, delta = hoeffding_samples(eps, c), 1 - c
        assert 2 * math.exp(-2 * n * eps**2) <= delta < 2 * math.exp(-2 * (n - 1) * eps**2)
    for bad in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(EhaarmError, match="^accuracy"):
            hoeffding_samples(bad, 0.95)


def test_rate_record():
    r = rate(3, 12, 0.9)
    assert r["rate"] == 0.25 and r["n"] == 12 and r["ci"] == list(clopper_pearson(3, 12, 0.9))
    assert np.isnan(rate(0, 0)["rate"])
