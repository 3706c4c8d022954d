"""core/seeding: the named streams are the derivations every stored run was made with, and
the two drivers of the tabular learner are one loop."""

from __future__ import annotations

import numpy as np

from safecli.core.seeding import (
    DiagnosticStream,
    Stream,
    init_seed,
    restore_rng_states,
    rng_states,
    stream_seed,
    training_generators,
)


def test_training_generators_are_the_seed_sequences_three_children():
    kids = np.random.SeedSequence(7).spawn(3)
    gens = training_generators(7)
    for gen, kid in zip(gens, kids, strict=True):
        assert np.array_equal(gen.random(5), np.random.default_rng(kid).random(5))
    # the tabular learner's spawn(2) was the first two of these children
    two = np.random.SeedSequence(7).spawn(2)
    assert np.array_equal(
        training_generators(7).act.random(3), np.random.default_rng(two[1]).random(3)
    )


def test_named_streams_keep_their_numbers():
    assert [int(s) for s in Stream] == [1, 2, 3, 7]  # unique: no alias hides a stream
    assert [int(s) for s in DiagnosticStream] == [3, 4, 5]
    assert stream_seed(5, Stream.CHECKPOINT_EVAL, 300).entropy == [5, 1, 300]
    assert stream_seed(5, Stream.FINAL_EVAL).entropy == [5, 2]
    assert stream_seed(5, Stream.REEVALUATION, 0).entropy == [5, 3, 0]
    assert stream_seed(5, DiagnosticStream.ROLLOUTS).entropy == [5, 5]
    expected = int(np.random.SeedSequence([5, 1001]).generate_state(1)[0])
    assert init_seed(5, 1) == expected


def test_rng_states_round_trip():
    gens = list(training_generators(3))
    saved = rng_states(gens)
    first = [g.random(4) for g in gens]
    restore_rng_states(gens, saved)
    assert all(np.array_equal(g.random(4), f) for g, f in zip(gens, first, strict=True))


def test_runner_trainer_and_train_tabular_safety_learn_the_same_table():
    from safecli.agents.tabular import train_tabular_safety
    from safecli.agents.tabular_trainer import TabularSafetyTrainer
    from safecli.config import AlgoSettings, TrainSettings
    from safecli.domains import get_domain

    steps, n_envs = 40, 8
    train = TrainSettings(
        train_steps=steps,
        learning_starts=1,
        checkpoint_every=20,
        eval_episodes=1,
        final_episodes=1,
    )
    trainer = TabularSafetyTrainer(
        get_domain("subhunt"), train, AlgoSettings(n_envs=n_envs), None, [4]
    )
    rollouts = []
    trainer.train(lambda ck: rollouts.append(ck.rollout[0]["episodes"]))
    alone = train_tabular_safety(
        steps * n_envs,
        seed=4,
        n_envs=n_envs,
        checkpoint_every=20 * n_envs,
        omega=trainer.algo.omega,
        gamma=trainer.gamma,
    )
    assert np.array_equal(trainer.agents[0].p, alone.p)
    assert np.array_equal(trainer.agents[0].n_sa, alone.n_sa)
    assert alone.n_s.sum() == steps * n_envs and len(rollouts) == 2
