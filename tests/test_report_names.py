"""One display name per algorithm in the Markdown tables, the figures' labels."""

from __future__ import annotations

from safecli.report.names import name_algorithms


def test_tables_name_algorithms_as_the_figures_do():
    assert name_algorithms("two-dqn < dqn") == "Two-DQN < DQN"
    assert name_algorithms("joint-dqn unsafe % at test") == "Joint-DQN unsafe % at test"
    assert name_algorithms("dqns and xdqn stay") == "dqns and xdqn stay"
