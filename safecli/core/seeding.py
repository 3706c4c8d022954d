"""Every generator a run draws from, derived from its seed in one place, the streams named.

A run's seed ``s`` feeds three derivations (the numbers are the ones stored runs were made
with, so changing any of them changes every result):

- training: ``SeedSequence(s).spawn(3)`` → the environment's, the exploration's and the
  replay sampler's generators (`training_generators`; the tabular learner, which has no
  replay, uses the first two — the same children, so the same draws);
- network initialisation: one torch seed per (run seed, learner),
  ``SeedSequence([s, 1000 + learner])`` (`init_seed`; learner 0 is Q, 1 is P_safe, 2 a
  cost critic, 3 Two-DQN stage 1's scout);
- evaluations and diagnostics: ``SeedSequence([s, stream, ...])`` with ``stream`` one of
  `Stream` / `DiagnosticStream` (`stream_seed`), so no evaluation repeats another's
  episodes or a training draw.

`rng_states` / `restore_rng_states` are the one way a generator's position is saved into a
checkpoint and put back.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from enum import IntEnum
from typing import NamedTuple

import numpy as np

INIT_SEED_OFFSET = 1000  # SeedSequence([seed, 1000 + learner]): clear of every Stream


class Stream(IntEnum):
    """The second word of ``SeedSequence([seed, stream, ...])``: who draws from it."""

    CHECKPOINT_EVAL = 1  # [seed, 1, step]: the frozen evaluation at a checkpoint (``train``)
    FINAL_EVAL = 2  # [seed, 2]: the final evaluation (``final``; the best checkpoint too)
    REEVALUATION = 3  # [seed, 3, eval_seed]: `safecli evaluate` and `safecli watch`
    RANDOM_REFERENCE = 7  # [seed, 7]: the random policy's reference return (reports)


class DiagnosticStream(IntEnum):
    """``SeedSequence([seed, stream])`` of `safecli report mask` (two words: never equal to
    a re-evaluation's three-word ``[seed, 3, eval_seed]``)."""

    TRACE = 3  # the recorded test episodes
    PAIRS = 4  # which (decision, action) pairs are rolled out
    ROLLOUTS = 5  # the Monte-Carlo rollouts from them


class TrainingGenerators(NamedTuple):
    env: np.random.Generator  # the simulator's draws (starts, dynamics)
    act: np.random.Generator  # ε-greedy's uniforms
    replay: np.random.Generator  # minibatch indices


def training_generators(seed: int) -> TrainingGenerators:
    """The three training generators of run seed ``seed``."""
    env, act, replay = np.random.SeedSequence(seed).spawn(3)
    return TrainingGenerators(*(np.random.default_rng(s) for s in (env, act, replay)))


def init_seed(seed: int, learner: int) -> int:
    """A torch init seed per (run seed, learner) — independent of the batch it trains in."""
    words = [seed, INIT_SEED_OFFSET + learner]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def stream_seed(
    seed: int, stream: Stream | DiagnosticStream, *words: int
) -> np.random.SeedSequence:
    """``SeedSequence([seed, stream, *words])``: an evaluation's or a diagnostic's entropy."""
    return np.random.SeedSequence([int(seed), int(stream), *(int(w) for w in words)])


def rng_states(gens: Iterable[np.random.Generator]) -> list[dict]:
    """Where each generator stands (plain dicts: they go into a ``weights_only`` file)."""
    return [g.bit_generator.state for g in gens]


def restore_rng_states(gens: Sequence[np.random.Generator], states: Sequence[dict]) -> None:
    """Put each generator back where `rng_states` found it."""
    for g, st in zip(gens, states, strict=True):
        g.bit_generator.state = st
