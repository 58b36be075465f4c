"""The binomial tail of the track integrity test, against exact decimal sums, at any n."""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import pytest

from muav_core.trackmanager import binomial_tail


def _exact(k: int, n: int, p: float) -> float:
    with localcontext() as ctx:
        ctx.prec = 60
        pd = Decimal(p)
        q = 1 - pd
        return float(sum(math.comb(n, i) * pd**i * q ** (n - i) for i in range(k, n + 1)))


@pytest.mark.parametrize(
    ("n", "p"), [(1, 0.3), (40, 0.2), (40, 3e-4), (100, 0.5), (2000, 3e-4), (2000, 0.2)]
)
def test_the_tail_matches_the_exact_sum(n: int, p: float) -> None:
    mean = int(n * p)
    for k in sorted({1, 2, 3, mean, mean + 1, mean + 5, n // 2, n - 1, n} - {0}):
        exact = _exact(k, n, p)
        if exact < 1e-300:  # below a float's range: the sum underflows to 0 as well
            assert binomial_tail(k, n, p) < 1e-290
            continue
        assert binomial_tail(k, n, p) == pytest.approx(exact, rel=1e-10), k


def test_a_team_of_250_over_20_epochs_does_not_overflow() -> None:
    """n = 5000 receiver-epochs: math.comb(5000, 2500) is about 1e1503, beyond a float."""
    p = 3e-4
    assert binomial_tail(1, 5000, p) == pytest.approx(-math.expm1(5000 * math.log1p(-p)))
    assert 0.0 < binomial_tail(12, 5000, p) < 1e-6  # 12 misses where 1.5 are expected
    assert binomial_tail(2500, 5000, 0.5) == pytest.approx(_exact(2500, 5000, 0.5), rel=1e-10)


def test_the_edges() -> None:
    assert binomial_tail(0, 10, 0.3) == 1.0 and binomial_tail(-1, 10, 0.3) == 1.0
    assert binomial_tail(11, 10, 0.3) == 0.0 and binomial_tail(1, 10, 0.0) == 0.0
    assert binomial_tail(3, 10, 1.0) == 1.0
    assert binomial_tail(10, 10, 0.3) == pytest.approx(0.3**10, rel=1e-12)
