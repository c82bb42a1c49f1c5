"""The re-fit's forward selection (twin.gap.refit.select): the parameter that closes most
joins while it closes enough and keeps enough of its effect its own; one the data
cannot tell from another is left out, not forced."""

import numpy as np

from twin.gap.refit import _separable, select

CFG = {"max_params": 4, "min_gain": 0.05, "min_separable": 0.1}


def _columns(seed=0, n=4000):
    rng = np.random.default_rng(seed)
    a, b, c = rng.standard_normal((3, n))
    twin_of_a = a + 0.02 * rng.standard_normal(n)  # 2 % of its effect its own
    return np.column_stack([a, b, twin_of_a, c]), rng


def test_the_true_parameter_is_chosen_and_its_twin_is_not_separable():
    J, rng = _columns()
    r = 0.8 * J[:, 0] + 0.3 * J[:, 1] + rng.standard_normal(len(J)) * 0.05
    chosen, gains, *_ = select(J, r, CFG)
    assert chosen[:2] == [0, 1]
    assert 2 not in chosen
    assert _separable(J, 2, chosen) < CFG["min_separable"]
    assert all(g >= CFG["min_gain"] for g in gains)


def test_nothing_is_chosen_for_noise_alone():
    J, rng = _columns(1)
    chosen, gains, *_ = select(J, 0.1 * rng.standard_normal(len(J)), CFG)
    assert chosen == [] and gains == []


def test_the_selection_stops_at_max_params():
    rng = np.random.default_rng(2)
    J = rng.standard_normal((3000, 6))
    chosen, *_ = select(J, J @ np.ones(6), {**CFG, "max_params": 3})
    assert len(chosen) == 3
