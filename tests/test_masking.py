"""The masking rules of Algorithm 1, pinned one by one."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safecli.agents.exploration import epsilon_greedy, greedy_allowed
from safecli.core.masking import allowed_actions, fallback_fired

p_tables = arrays(
    np.float64, st.tuples(st.integers(1, 20), st.integers(2, 6)), elements=st.floats(0, 1)
)


@given(p=p_tables, theta=st.floats(0, 1))
def test_allowed_set_is_threshold_or_argmax_fallback(p, theta):
    allowed = allowed_actions(p, theta)
    for row, ok in zip(p, allowed, strict=True):
        if (row >= theta).any():
            assert np.array_equal(ok, row >= theta)
        else:
            assert ok.sum() == 1 and ok[row.argmax()]


@given(p=p_tables, theta=st.floats(0, 1), seed=st.integers(0, 2**31))
@settings(max_examples=60)
def test_epsilon_random_draws_never_pick_a_disallowed_action(p, theta, seed):
    rng = np.random.default_rng(seed)
    allowed = allowed_actions(p, theta)
    q = torch.from_numpy(rng.normal(size=p.shape))
    for _ in range(20):
        u = rng.random((len(p), 2))
        a = epsilon_greedy(q, torch.from_numpy(allowed), 1.0, u[:, 0], u[:, 1])
        assert allowed[np.arange(len(p)), a].all()


def test_epsilon_random_draws_cover_all_allowed_actions_uniformly():
    allowed = torch.tensor([[True, False, True, True]])
    q = torch.zeros(1, 4)
    rng = np.random.default_rng(0)
    picks = [epsilon_greedy(q, allowed, 1.0, np.zeros(1), rng.random(1))[0] for _ in range(3000)]
    counts = np.bincount(picks, minlength=4)
    assert counts[1] == 0 and all(abs(c / 3000 - 1 / 3) < 0.04 for c in counts[[0, 2, 3]])


def test_greedy_picks_the_best_allowed_action():
    q = torch.tensor([[5.0, 1.0, 3.0, 4.0]])
    allowed = torch.tensor([[False, True, True, False]])
    assert greedy_allowed(q, allowed).item() == 2


def test_fallback_is_argmax_of_p_safe():
    p = np.array([[0.2, 0.7, 0.5], [0.995, 0.1, 0.999]])
    assert fallback_fired(p, 0.99).tolist() == [True, False]
    assert allowed_actions(p, 0.99).tolist() == [[False, True, False], [True, False, True]]


def test_theta_zero_allows_everything():
    p = np.random.default_rng(1).random((50, 4))
    assert allowed_actions(p, 0.0).all()
