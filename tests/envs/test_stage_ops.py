"""The shared stage arithmetic and the result row's column map, against independent forms."""

from __future__ import annotations

import numpy as np
import pytest

from hri_games.envs.stage_ops import full_sums
from hri_games.envs.stages import AGENTS, TERMS, result_column, result_columns, result_dtype


def test_result_column_reads_the_records_fields():
    """Each column names the entry of the structured record it reads (a row of distinct
    values, read as flat float64)."""
    m = 3
    record = np.zeros(1, result_dtype(m))
    flat = record.view(np.float64)
    flat[:] = np.arange(flat.size)
    columns = result_columns(m)
    for j, agent in enumerate(AGENTS):
        for field in ("reward", "cost"):
            assert flat[result_column(columns, field, agent)] == record[field][0, j]
        for t, term in enumerate(TERMS):
            assert flat[result_column(columns, term, agent)] == record["terms"][0, j, t]
        assert result_column(columns, "terms", agent) == result_column(columns, TERMS[0], agent)
    for field in ("u_mean", "f_mean", "safety", "terminated", "truncated"):
        assert flat[result_column(columns, field)] == np.ravel(record[field][0])[0]


_BAD = [("reward", None, "agent"), ("tracking", "nobody", "agent"), ("u_mean", "robot", "agent"),
        ("speed", None, "field")]  # fmt: skip


@pytest.mark.parametrize(("field", "agent", "argument"), _BAD)
def test_result_column_rejects_bad_input(field, agent, argument):
    with pytest.raises(ValueError, match=f"^{argument} must"):
        result_column(result_columns(2), field, agent)


def test_full_sums_are_the_samples_products():
    """``sums[t, a, e] = sum_j samples[a, t, j] samples[e, t, j]`` (numpy's einsum)."""
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(3, 5, 7))
    sums = np.full((5, 3, 3), np.nan)
    full_sums(samples, sums)
    np.testing.assert_allclose(sums, np.einsum("atj,etj->tae", samples, samples), rtol=1e-13)
