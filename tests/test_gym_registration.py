"""gym.make("safecli/…") in either import order; the time limit in the registered spec.

Import order matters only in a fresh interpreter, so those tests run a child Python.
"""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import pytest

import safecli  # noqa: F401  (registers)
from safecli.domains.registry import DOMAINS


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "code",
    [
        "import safecli, gymnasium as gym; gym.make('safecli/SubHunt-v0')",
        "import gymnasium as gym, safecli; gym.make('safecli/SubHunt-v0')",
        "import safecli, gymnasium as gym; gym.make('safecli:safecli/SubHunt-v0')",
        "import gymnasium as gym; gym.make('safecli:safecli/SubHunt-v0')",
        "import safecli.api, gymnasium as gym; gym.make_vec('safecli/SubHunt-v0', num_envs=2)",
    ],
    ids=["safecli-first", "gymnasium-first", "prefix-after-safecli", "prefix-alone", "make-vec"],
)
def test_make_works_in_every_import_order(code):
    result = _python(code)
    assert result.returncode == 0, result.stderr


def test_import_safecli_does_not_import_gymnasium_or_torch():
    result = _python(
        "import sys, safecli; print(sorted({'gymnasium', 'torch'} & set(sys.modules)))"
    )
    assert result.stdout.strip() == "[]", result.stderr


@pytest.mark.parametrize("name", ["subhunt", "continuum", "navigation", "urban"])
def test_time_limit_is_the_specs_max_episode_steps(name):
    spec = DOMAINS[name]
    assert gym.spec(spec.gym_id).max_episode_steps == spec.train_max_steps
    assert "max_steps" not in gym.spec(spec.gym_id).kwargs


def test_time_limit_truncates_at_an_overridden_limit():
    env = gym.make("safecli/ContinuumWorld-v0", max_episode_steps=3)
    env.reset(seed=1)  # action 0 from this start runs three steps without a terminal
    flags = [env.step(0)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_vector_env_truncates_at_the_specs_limit():
    vec = gym.make_vec("safecli/ContinuumWorld-v0", num_envs=2, max_episode_steps=3)
    assert vec.sim.max_steps == 3
