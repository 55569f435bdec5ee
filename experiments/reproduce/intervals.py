"""Differences of two methods' means over seeds with a 95 % interval, and the three-way
verdict of a claim.

The interval is Welch's t interval over runs (seeds): ``d = mean_a - mean_b``, standard error
``sqrt(s_a^2 / n_a + s_b^2 / n_b)`` (ddof 1), Welch-Satterthwaite degrees of freedom. A fixed
number (a stat with ``"fixed": True``: a threshold of the paper) adds no variance. A method with
one run has a seed spread we did not measure: it borrows the other side's (equal variances
assumed, with the other side's degrees of freedom), so a single seed is never read as exact.
A difference whose sides both have one run has no interval. Seeds are the unit because a
run's episodes are the same for every method (one evaluation key), so the seed-to-seed spread
is the noise that a rerun would show.

Verdicts of a claim "a > b" (or several such comparisons, all to hold):
  - "held": every comparison's interval lies above zero;
  - "did not hold": some comparison's interval lies below zero;
  - "inconclusive": otherwise (an interval covers zero, or has too few runs).
"""

from __future__ import annotations

import math

from scipy import stats as _st

__all__ = ["HELD", "NOT_HELD", "INCONCLUSIVE", "difference", "verdict", "fmt_difference"]

HELD, NOT_HELD, INCONCLUSIVE = "held", "did not hold", "inconclusive"
LEVEL = 0.95


def difference(a: dict | None, b: dict | None, level: float = LEVEL) -> dict | None:
    """``a - b`` of two `runs.stat` dicts (mean, std, n; ``fixed`` True for a fixed number) with
    its t interval.

    Returns ``{"diff", "low", "high", "df", "n_a", "n_b", "borrowed"}`` (``low``/``high`` None
    when there is no interval: both sides have a single value; ``borrowed`` True when a
    one-run side took the other's variance), or None when a side is missing."""
    if a is None or b is None:
        return None
    d = a["mean"] - b["mean"]
    out = {"diff": d, "low": None, "high": None, "df": None, "n_a": a["n"], "n_b": b["n"]}
    out["borrowed"] = False
    if a["n"] < 2 and b["n"] < 2:
        return out
    one, many = (a, b) if a["n"] < 2 else (b, a) if b["n"] < 2 else (None, None)
    if one is not None and not one.get("fixed") and not many.get("fixed"):
        # one seed: its spread is the other side's (the pooled equal-variance interval)
        se2, df = many["std"] ** 2 * (1 / many["n"] + 1), many["n"] - 1
        out["borrowed"] = True
    else:
        parts = [(s["std"] ** 2 / s["n"], s["n"] - 1) for s in (a, b) if s["n"] > 1]
        parts = [(v, k) for v, k in parts if v > 0]
        se2 = sum(v for v, _ in parts)
        df = se2**2 / sum(v**2 / k for v, k in parts) if parts else math.inf
    if se2 == 0.0:  # identical runs: a degenerate interval at the difference
        out.update(low=d, high=d, df=math.inf)
        return out
    half = float(_st.t.ppf(0.5 + level / 2, df)) * math.sqrt(se2)
    out.update(low=d - half, high=d + half, df=df)
    return out


def verdict(diffs: list[dict | None]) -> str:
    """The three-way verdict of "every difference is > 0" (differences as `difference`)."""
    if not diffs or any(x is None for x in diffs):
        return INCONCLUSIVE
    if any(x["high"] is not None and x["high"] < 0 for x in diffs):
        return NOT_HELD
    if all(x["low"] is not None and x["low"] > 0 for x in diffs):
        return HELD
    return INCONCLUSIVE


def fmt_difference(x: dict | None, digits: int = 1) -> str:
    """ "+1.2 [0.3, 2.1]" (the difference and its interval; "[0.3, 2.1; one seed]" when a side
    of one run borrowed the other's spread), "+1.2 [no interval]", or "-"."""
    if x is None:
        return "-"
    if x["low"] is None:
        return f"{x['diff']:+.{digits}f} [no interval]"
    one = "; one seed" if x.get("borrowed") else ""
    return f"{x['diff']:+.{digits}f} [{x['low']:+.{digits}f}, {x['high']:+.{digits}f}{one}]"
