"""Every domain's frame (`safecli watch`'s GIFs, `env.render()`) says what its colours are."""

from __future__ import annotations

import numpy as np
import pytest

from safecli.domains import get_domain
from safecli.domains.base import RowRNG


@pytest.mark.parametrize("env", ["subhunt", "continuum", "navigation", "urban"])
def test_a_frame_carries_a_legend(env, monkeypatch):
    import safecli.domains.rendering as rendering

    seen = []
    real = rendering.add_legend
    monkeypatch.setattr(
        rendering,
        "add_legend",
        lambda ax, entries, **kw: (seen.append(entries), real(ax, entries, **kw)),
    )
    sim = get_domain(env).make_sim(1)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    trace = [{k: np.copy(v) for k, v in sim.state.items()}]
    frame = sim.render_frame(trace)
    assert frame.ndim == 3 and frame.shape[-1] == 3
    (entries,) = seen
    assert len(entries) >= 3 and all(label for label, _, _ in entries)
