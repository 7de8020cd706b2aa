"""The discrete Bayes filter on the book's door; resampling schemes."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import BadConfigError
from pipeline.filters.discrete import bayes_filter, door_example
from pipeline.filters.resampling import RESAMPLERS, effective_sample_size, resampler, row_resampler


def test_the_books_door_example() -> None:
    m = door_example()
    bel = np.array([0.5, 0.5])
    # Step 1: do nothing, sense open -> bel(open) = 0.75 (the book's numbers).
    bel = bayes_filter(bel, m, "do_nothing", "sense_open")
    np.testing.assert_allclose(bel, [0.75, 0.25])
    # Step 2: push, sense open -> predicted 0.95 open, then 0.983 after the measurement.
    from pipeline.filters.discrete import predict

    np.testing.assert_allclose(predict(bel, m, "push"), [0.95, 0.05])
    bel = bayes_filter(bel, m, "push", "sense_open")
    np.testing.assert_allclose(bel, [0.983, 0.017], atol=5e-4)
    with pytest.raises(BadConfigError, match="unknown control 'pull'"):
        bayes_filter(bel, m, "pull", None)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_resamplers_are_unbiased(name: str) -> None:
    w = np.array([0.5, 0.3, 0.15, 0.05])
    rng = np.random.default_rng(0)
    counts = np.zeros(4)
    for _ in range(400):
        idx = resampler(name)(w, 100, rng)
        assert idx.shape == (100,) and (np.diff(idx) >= 0).all()
        counts += np.bincount(idx, minlength=4)
    np.testing.assert_allclose(counts / (400 * 100), w, atol=0.01)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_a_scheme_over_rows_draws_what_a_call_a_row_draws(name: str) -> None:
    """The hypotheses are thinned together: the indices, and the random stream after them, must
    be those of one call of the scheme per row in order (unnormalised rows of other scales)."""
    w = np.random.default_rng(1).uniform(size=(5, 40)) * np.array([[1.0], [1e-300], [3.0], [1e5], [0.5]])
    w[2, :30] = 0.0
    one, rows = np.random.default_rng(7), np.random.default_rng(7)
    expect = np.stack([resampler(name)(row, 25, one) for row in w])
    np.testing.assert_array_equal(row_resampler(name)(w, 25, rows), expect)
    assert rows.uniform() == one.uniform()
    assert row_resampler(name)(w[:0], 25, rows).shape == (0, 25)
    with pytest.raises(ValueError, match="positive finite sum"):
        row_resampler(name)(np.zeros((2, 3)), 4, rows)
    with pytest.raises(BadConfigError, match="unknown resampling scheme"):
        row_resampler("magic")


def test_low_variance_keeps_deterministic_shares() -> None:
    w = np.array([0.5, 0.25, 0.25])
    for seed in range(20):
        c = np.bincount(resampler("low_variance")(w, 8, np.random.default_rng(seed)), minlength=3)
        assert c.tolist() == [4, 2, 2]
    assert effective_sample_size(np.ones(10)) == pytest.approx(10.0)
    with pytest.raises(BadConfigError, match="unknown resampling scheme"):
        resampler("magic")


def test_pointer_merge_is_a_binary_search() -> None:
    """The resamplers' merge gives what searchsorted(side="right") gives, zero weights and a total
    short of the last pointer included."""
    from pipeline.filters.resampling import _search

    rng = np.random.default_rng(3)
    w = rng.uniform(size=200) * (rng.uniform(size=200) < 0.6)
    cdf = np.cumsum(w / w.sum()) * (1 - 1e-12)
    u = np.sort(np.concatenate([rng.uniform(size=500), [0.0, 1.0], cdf[[5, 50]]]))
    expect = np.minimum(np.searchsorted(cdf, u, side="right"), cdf.shape[0] - 1)
    np.testing.assert_array_equal(_search(cdf, u), expect)
    assert (w[_search(cdf, u[:-1])] > 0).all()  # a zero weight is never drawn
