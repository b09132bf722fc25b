"""How two controllers' scores on the same arrays are compared: one place for every report.

Scores are cycles per metre on the same seeded arrays from identical starts, so every
comparison is *paired* (array by array). A single jam moves a mean by a cycle per metre, so the
median is shown beside the mean, the Wilcoxon signed-rank test (no normality assumed) says
whether the per-array differences lean one way, and a paired bootstrap over the arrays gives a
95 % interval of the ratio of means (learned / baseline; below 1 is fewer cycles per metre).
Non-finite scores (a snake that did not move) are dropped pairwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

#: The paper's margin: 1 - 3.27 / 4.28 (its hardware means).
TARGET_GAIN = 0.24
#: Paired bootstrap resamples of the arrays; fixed seed, so a report is reproducible.
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def _finite(values: Sequence[float | None]) -> np.ndarray:
    return np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)


def summary(values: Sequence[float | None]) -> dict[str, Any]:
    """Per-array scores (None where not finite) with their mean, median and variance."""
    finite = _finite(values)
    ok = finite.size > 0
    return {
        "trials": [None if v is None or not math.isfinite(v) else float(v) for v in values],
        "mean": float(finite.mean()) if ok else None,
        "median": float(np.median(finite)) if ok else None,
        "variance": float(finite.var()) if ok else None,
    }


def paired(learned: Sequence[float | None], baseline: Sequence[float | None]) -> dict[str, Any]:
    """``learned`` against ``baseline`` on the same arrays (lower is better).

    Returns ``gain`` (1 - mean ratio: the fraction fewer cycles per metre), ``ratio`` and its
    bootstrap ``ratio_ci95``, ``median_gain``, the arrays where learned is better,
    ``wilcoxon_p`` (two-sided; None under 6 pairs or when every difference is 0) and
    ``smaller_variance``.
    """
    if len(learned) != len(baseline):
        raise ValueError(f"paired scores need equal lengths, got {len(learned)}, {len(baseline)}")
    pairs = np.array(
        [
            (a, b)
            for a, b in zip(learned, baseline, strict=True)
            if a is not None and b is not None and math.isfinite(a) and math.isfinite(b)
        ],
        dtype=np.float64,
    ).reshape(-1, 2)
    n = len(pairs)
    if n == 0:
        return {"n": 0, "gain": None, "ratio": None, "ratio_ci95": None, "median_gain": None,
                "better_trials": 0, "wilcoxon_p": None, "smaller_variance": None}  # fmt: skip
    a, b = pairs[:, 0], pairs[:, 1]
    ratio = float(a.mean() / b.mean())
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    index = rng.integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    ratios = a[index].mean(axis=1) / b[index].mean(axis=1)
    low, high = np.percentile(ratios, [2.5, 97.5])
    p_value = None
    if n >= 6 and np.any(a != b):
        from scipy.stats import wilcoxon

        p_value = float(wilcoxon(a, b).pvalue)
    return {
        "n": n,
        "gain": 1.0 - ratio,
        "ratio": ratio,
        "ratio_ci95": [float(low), float(high)],
        "median_gain": 1.0 - float(np.median(a)) / float(np.median(b)),
        "better_trials": int((a < b).sum()),
        "wilcoxon_p": p_value,
        "smaller_variance": bool(a.var() < b.var()),
    }


def verdict(learned: Sequence[float | None], compliant: Sequence[float | None]) -> dict[str, Any]:
    """:func:`paired` plus the paper's target: >= 24 % fewer cycles/m with a smaller variance."""
    result = paired(learned, compliant)
    gain = result["gain"]
    result["target"] = bool(gain is not None and gain >= TARGET_GAIN and result["smaller_variance"])
    return result


def fewer_or_more(gain: float | None) -> str:
    """``gain`` in words: "12.3 % fewer" or "4.5 % more" (never a negative "fewer")."""
    if gain is None or not math.isfinite(gain):
        return "not comparable"
    word = "fewer" if gain >= 0 else "more"
    return f"{100 * abs(gain):.1f} % {word}"


def describe(name: str, result: dict[str, Any], baseline: str) -> str:
    """One line of a paired comparison for a terminal."""
    if not result["n"]:
        return f"{name} vs {baseline}: no finite pair"
    low, high = result["ratio_ci95"]
    p = result["wilcoxon_p"]
    p_text = "n/a" if p is None else f"{p:.3g}"
    return (
        f"{name} vs {baseline}: {fewer_or_more(result['gain'])} cycles/m (ratio "
        f"{result['ratio']:.3f}, 95 % CI {low:.3f}-{high:.3f}), median "
        f"{fewer_or_more(result['median_gain'])}, better on {result['better_trials']} of "
        f"{result['n']} arrays, Wilcoxon p = {p_text}"
    )
