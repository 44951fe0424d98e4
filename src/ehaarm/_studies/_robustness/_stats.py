"""The statistics of a Monte Carlo study: exact binomial confidence intervals of a rate and
the number of samples a rate's accuracy needs. Each rate the project reports (envelope held,
saturated, failed; a tuned gain set's held-out envelope rate) carries its interval from here.

A rate estimated from n independent draws, k of them successes, is Binomial(n, p). The
Clopper-Pearson interval inverts the two binomial tails exactly (no normal approximation,
so it holds for small n and for k = 0 or k = n): at confidence C = 1 - alpha,

    lo = Beta(alpha/2; k, n - k + 1),   hi = Beta(1 - alpha/2; k + 1, n - k),

with lo = 0 when k = 0 and hi = 1 when k = n. The sample size for an additive accuracy EPS
at confidence C comes from Hoeffding's (the additive Chernoff) bound
P(|k/n - p| >= EPS) <= 2 exp(-2 n EPS^2): n >= ln(2 / (1 - C)) / (2 EPS^2), independent of
p (Tempo, Calafiore and Dabbene, *Randomized Algorithms for Analysis and Control of
Uncertain Systems*, 2nd ed., Springer 2013, ch. 8)."""

from __future__ import annotations

import math

from ..._errors import SpecError

DEFAULT_CONFIDENCE = 0.95


def check_confidence(c: float, field: str = "confidence") -> float:
    """The confidence level ``c`` as a float if it lies in (0, 1) (e.g. 0.95), else a
    :class:`SpecError` of ``field``."""
    c = float(c)
    if not (0.0 < c < 1.0):
        raise SpecError(field, f"{{{field}}} must be in (0, 1) (e.g. 0.95), got {c!r}")
    return c


def clopper_pearson(k: int, n: int, confidence: float = DEFAULT_CONFIDENCE) -> tuple[float, float]:
    """The exact two-sided interval [lo, hi] of a binomial rate, k successes in n draws.
    With n = 0 nothing is known: [0, 1]."""
    # scipy.stats adds 3.5 s to every command's start; only a sweep's summary needs it
    from scipy.stats import beta

    k, n = int(k), int(n)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    alpha = 1.0 - check_confidence(confidence, "confidence")
    lo = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return lo, hi


def lower_bound(k: int, n: int, confidence: float) -> float:
    """The exact one-sided lower confidence bound of a binomial rate: the p below which
    observing k or more successes has probability at most 1 - confidence."""
    # scipy.stats adds 3.5 s to every command's start; only a sweep's summary needs it
    from scipy.stats import beta

    k, n = int(k), int(n)
    if n == 0 or k == 0:
        return 0.0
    return float(beta.ppf(1.0 - check_confidence(confidence, "confidence"), k, n - k + 1))


def hoeffding_samples(accuracy: float, confidence: float) -> int:
    """Samples n for |rate - p| < ``accuracy`` with probability >= ``confidence``, by
    Hoeffding's bound: the smallest n >= ln(2 / delta) / (2 accuracy^2), delta = 1 -
    confidence (e.g. 0.05 at 0.99: 1060)."""
    accuracy = float(accuracy)
    if not (0.0 < accuracy < 1.0):
        raise SpecError("accuracy", f"{{accuracy}} must be in (0, 1) (e.g. 0.05), got {accuracy!r}")
    delta = 1.0 - check_confidence(confidence)
    return math.ceil(math.log(2.0 / delta) / (2.0 * accuracy**2))


def rate(k: int, n: int, confidence: float = DEFAULT_CONFIDENCE) -> dict:
    """A rate as reported: {"k", "n", "rate", "ci": [lo, hi], "confidence"}."""
    lo, hi = clopper_pearson(k, n, confidence)
    return {
        "k": int(k),
        "n": int(n),
        "rate": float(k / n) if n else float("nan"),
        "ci": [lo, hi],
        "confidence": float(confidence),
    }


def format_rate(r: dict) -> str:
    """'88.2 % [86.1, 90.1] of 1023' (percent, the interval at the rate's confidence)."""
    if not r["n"]:
        return "-- (no samples)"
    lo, hi = r["ci"]
    return f"{100 * r['rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] of {r['n']}"
