"""Differences of two methods' means over seeds with a 95 % interval, and the three-way
verdict of a claim.

The interval is Welch's t interval over runs (seeds): ``d = mean_a - mean_b``, standard error
``sqrt(s_a^2 / n_a + s_b^2 / n_b)`` (ddof 1), Welch-Satterthwaite degrees of freedom. A side with
one run (the random walk is one evaluation of fixed episodes) adds no variance; a difference
whose sides both have one run has no interval. Seeds are the unit because a run's episodes are
the same for every method (one evaluation key), so the seed-to-seed spread is the noise that a
rerun would show.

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
    """``a - b`` of two `runs.stat` dicts (mean, std, n) with its t interval.

    Returns ``{"diff", "low", "high", "df", "n_a", "n_b"}`` (``low``/``high`` None when there
    is no interval: both sides have a single run), or None when a side is missing."""
    if a is None or b is None:
        return None
    d = a["mean"] - b["mean"]
    va = a["std"] ** 2 / a["n"] if a["n"] > 1 else 0.0
    vb = b["std"] ** 2 / b["n"] if b["n"] > 1 else 0.0
    out = {"diff": d, "low": None, "high": None, "df": None, "n_a": a["n"], "n_b": b["n"]}
    if a["n"] < 2 and b["n"] < 2:
        return out
    se2 = va + vb
    parts = [(v, n) for v, n in ((va, a["n"]), (vb, b["n"])) if n > 1 and v > 0]
    if se2 == 0.0 or not parts:  # identical runs: a degenerate interval at the difference
        out.update(low=d, high=d, df=math.inf)
        return out
    df = se2**2 / sum(v**2 / (n - 1) for v, n in parts)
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
    """ "+1.2 [0.3, 2.1]" (the difference and its interval), "+1.2 [no interval]", or "-"."""
    if x is None:
        return "-"
    if x["low"] is None:
        return f"{x['diff']:+.{digits}f} [no interval]"
    return f"{x['diff']:+.{digits}f} [{x['low']:+.{digits}f}, {x['high']:+.{digits}f}]"
