"""A toy algorithm for tests/test_algorithm_table.py: the one module a new algorithm needs
(its row is added by the test). DQN's loop under another name."""

from __future__ import annotations

from safecli.agents.dqn import DQN


class ToyDQN(DQN):
    """Plain DQN: what matters is that only its row names it anywhere."""
