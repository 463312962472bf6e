import numpy as np
import pytest

from tls_assist.benchmark.stats import percentile, summary


@pytest.mark.parametrize(
    "values, q, expected",
    [
        ([1, 2, 3, 4], 50, 2.5),
        ([3, 1, 2], 50, 2.0),
        (list(range(1, 21)), 95, 19.05),
        (list(range(1, 101)), 95, 95.05),
        ([7.0], 95, 7.0),
        ([5, 1, 9, 3], 0, 1.0),
        ([5, 1, 9, 3], 100, 9.0),
    ],
)
def test_percentile_on_known_lists(values, q, expected):
    assert percentile(values, q) == pytest.approx(expected)


def test_percentile_agrees_with_numpy():
    data = np.random.default_rng(1).exponential(30.0, 37).tolist()
    for q in (5, 50, 90, 95, 99):
        assert percentile(data, q) == pytest.approx(float(np.percentile(data, q)))


def test_percentile_refuses_empty_and_out_of_range():
    with pytest.raises(ValueError, match="empty"):
        percentile([], 50)
    with pytest.raises(ValueError, match="0, 100"):
        percentile([1.0], 101)


def test_summary():
    s = summary([10.0, 20.0, 30.0, 40.0, 1000.0])
    assert s == {"n": 5, "p50": 30.0, "p95": 808.0, "mean": 220.0, "min": 10.0, "max": 1000.0}
    assert summary([])["p50"] is None
