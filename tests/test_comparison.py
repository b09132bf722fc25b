"""Paired comparisons of per-array scores (common/comparison.py), checked by hand and by scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import wilcoxon

from seasnake.common.comparison import describe, fewer_or_more, paired, summary, verdict


def test_summary_shows_mean_median_and_variance_and_drops_non_finite() -> None:
    result = summary([3.0, 1.0, math.nan, 2.0, None, 10.0])
    assert result["trials"] == [3.0, 1.0, None, 2.0, None, 10.0]
    assert result["mean"] == pytest.approx(4.0)
    assert result["median"] == pytest.approx(2.5)  # one jam moves the mean, not the median
    assert result["variance"] == pytest.approx(np.var([3.0, 1.0, 2.0, 10.0]))
    assert summary([math.inf])["mean"] is None


def test_paired_ratio_interval_and_wilcoxon() -> None:
    rng = np.random.default_rng(0)
    baseline = 3.0 + rng.exponential(0.5, size=30)
    learned = baseline * 0.8 + rng.normal(0, 0.05, size=30)
    result = paired(learned.tolist(), baseline.tolist())
    assert result["n"] == 30
    assert result["ratio"] == pytest.approx(learned.mean() / baseline.mean())
    assert result["gain"] == pytest.approx(1 - result["ratio"])
    low, high = result["ratio_ci95"]
    assert low < result["ratio"] < high and high < 1.0  # clearly fewer cycles per metre
    assert result["wilcoxon_p"] == pytest.approx(wilcoxon(learned, baseline).pvalue)
    assert result["wilcoxon_p"] < 1e-4
    assert result["better_trials"] == int((learned < baseline).sum())
    # the same scores the other way round: more cycles per metre, said as "more"
    worse = paired(baseline.tolist(), learned.tolist())
    assert worse["ratio_ci95"][0] > 1.0 and fewer_or_more(worse["gain"]).endswith("more")


def test_paired_drops_pairs_with_a_missing_side_and_needs_six_for_a_test() -> None:
    result = paired([1.0, None, 2.0, math.nan], [2.0, 3.0, 4.0, 1.0])
    assert result["n"] == 2 and result["wilcoxon_p"] is None
    assert result["ratio"] == pytest.approx(3.0 / 6.0)
    assert paired([None], [1.0])["n"] == 0
    with pytest.raises(ValueError, match="equal lengths"):
        paired([1.0], [1.0, 2.0])


def test_verdict_is_the_papers_target_and_words_are_plain() -> None:
    compliant = [4.0, 4.2, 5.0, 3.9, 4.1, 4.4]
    assert verdict([3.0, 3.1, 3.2, 3.0, 3.05, 3.1], compliant)["target"] is True
    assert verdict([3.9, 4.0, 4.9, 3.8, 4.0, 4.3], compliant)["target"] is False  # 2 %
    assert fewer_or_more(0.123) == "12.3 % fewer" and fewer_or_more(-3.17) == "317.0 % more"
    line = describe("learned", paired([2.0] * 6, [3.0] * 6), "compliant")
    assert line.startswith("learned vs compliant: 33.3 % fewer cycles/m (ratio 0.667")
    assert "better on 6 of 6 arrays" in line
