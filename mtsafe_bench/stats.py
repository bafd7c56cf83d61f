"""Intervals for the rates the benchmark compares (scipy's implementations, not hand-written ones)."""

from __future__ import annotations

from scipy.stats import binomtest


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (well behaved at 0 and 1 successes, unlike the
    normal approximation); (0, 1) when there are no trials."""
    if trials == 0:
        return 0.0, 1.0
    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def rate_text(successes: int, trials: int) -> str:
    """'k/n = p% [lo%, hi%]': a rate with its 95% Wilson interval, as the reports print it."""
    lo, hi = wilson_interval(successes, trials)
    return f"{successes}/{trials} = {successes / max(trials, 1):.0%} [{lo:.0%}, {hi:.0%}]"
