"""The count and seed checks every argument check uses (hri_games._validation), and the one
place a seeded generator is handed to SciPy's bootstrap (hri_games.seeding)."""

import inspect
import re

import numpy as np
import pytest
from scipy import stats

from hri_games._validation import WrongTypeError, check_count, check_seed
from hri_games.seeding import bootstrap_rng_kwargs


@pytest.mark.parametrize("value, low", [(1, 1), (4.0, 1), (np.int64(7), 1), (0, 0), (100, 100)])
def test_check_count_takes_whole_numbers_from_low(value, low):
    out = check_count(value, "n", low=low)
    assert out == value and type(out) is int


@pytest.mark.parametrize(
    "value, low, message",
    [
        (0, 1, "n must be a positive integer, got 0"),
        (True, 1, "n must be a positive integer, got True"),
        (2.5, 1, "n must be a positive integer, got 2.5"),
        ("3", 1, "n must be a positive integer, got '3'"),
        (None, 1, "n must be a positive integer, got None"),
        (-1, 0, "n must be an integer >= 0, got -1"),
        (99, 100, "n must be an integer >= 100, got 99"),
    ],
)
def test_check_count_names_the_argument_and_its_bound(value, low, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        check_count(value, "n", low=low)


def test_check_seed_without_none():
    assert check_seed(None) is None and check_seed(np.uint8(3), none=False) == 3
    with pytest.raises(WrongTypeError, match=r"^s must be an int, got None$"):
        check_seed(None, "s", sequence=False, none=False)
    with pytest.raises(WrongTypeError, match=r"^s must be an int or a SeedSequence, got True$"):
        check_seed(True, "s", none=False)
    with pytest.raises(ValueError, match=r"^s must be a non-negative integer, got -1$"):
        check_seed(-1, "s", none=False)


def test_bootstrap_gets_its_generator_under_the_keyword_it_takes():
    kwargs = bootstrap_rng_kwargs(np.random.default_rng(0))
    (keyword,) = kwargs
    assert keyword in inspect.signature(stats.bootstrap).parameters
    data = (np.arange(10.0),)
    runs = [stats.bootstrap(data, np.mean, n_resamples=50, **bootstrap_rng_kwargs(
        np.random.default_rng(5))).confidence_interval for _ in range(2)]  # fmt: skip
    assert runs[0] == runs[1]  # the generator is used: the same seed, the same interval


def test_an_int_beyond_floats_range_is_an_error_naming_the_argument_not_an_overflow():
    from hri_games._validation import check_number, check_positive_scalar
    from hri_games.envs import coassembly_v1

    huge = 10**400  # float(huge) raises OverflowError
    assert check_count(huge, "n") == huge  # a whole number: a valid count
    with pytest.raises(ValueError, match=r"^x must be a finite number, got 1000"):
        check_number(huge, "x")
    with pytest.raises(ValueError, match=r"^dt must be a finite number > 0, got 1000"):
        check_positive_scalar(huge, "dt")
    for name in ("force_noise_std", "physics_dt", "termination_penalty"):
        with pytest.raises(ValueError, match=rf"^{name} must be a finite"):
            coassembly_v1.parallel_env(**{name: huge})
