"""Wilson intervals and the exact McNemar test against values computed independently."""

from __future__ import annotations

import math

import pytest

from toolkit.stats import mcnemar_exact, wilson_interval


def test_wilson_matches_the_textbook_values() -> None:
    # Newcombe (1998), Table I: 81/263 -> (0.2553, 0.3662); 15/148 -> (0.0624, 0.1605)
    lo, hi = wilson_interval(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)
    lo, hi = wilson_interval(15, 148)
    assert (round(lo, 4), round(hi, 4)) == (0.0624, 0.1605)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    assert 0.0 < wilson_interval(0, 10)[1] < 0.35
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_mcnemar_exact_is_the_binomial_sign_test() -> None:
    a = [True] * 10 + [False] * 2 + [True] * 30 + [False] * 58
    b = [False] * 10 + [True] * 2 + [True] * 30 + [False] * 58
    t = mcnemar_exact(a, b)
    assert (t.a_only, t.b_only, t.both, t.neither) == (10, 2, 30, 58)
    expected = 2 * sum(math.comb(12, i) for i in range(3)) / 2**12  # 0.0386
    assert t.p_value == pytest.approx(expected) and round(t.p_value, 4) == 0.0386
    assert mcnemar_exact([True, False], [True, False]).p_value == 1.0
    assert mcnemar_exact([True] * 5, [False] * 5).p_value == pytest.approx(2 / 32)
