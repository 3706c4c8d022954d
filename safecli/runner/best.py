"""Deploying the best checkpoint: per seed, the deployed networks at the checkpoint whose
frozen-policy evaluation had the highest return, re-scored on the final episodes.

Training with an oscillating learner (Navigation's DQN solves the lap by 30 k steps and can
lose it in the last 10–20 k) makes the last iterate a lottery; the paper's lab's DQN
library restores the best-evaluated weights at the end of training. This keeps both: the
last iterate stays phase ``final`` (Table 1's default) and the best checkpoint is phase
``final_best``, scored on the same final-evaluation episodes, so the two are paired.

Selection uses only the checkpoint evaluations (their own episodes, ``[seed, 1, step]``),
never the final ones; a later checkpoint wins ties. For Two-DQN only its last stage's
checkpoints count (stage 1's policy is argmax P_safe, not the deployed masked DQN).

Both trackers here are `CheckpointObserver`s: the job calls every observer a run asks for
at each checkpoint, as a callback list (Stable-Baselines3's ``EvalCallback`` keeps the
best model the same way), and saves their state with its own.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from contextlib import contextmanager
from typing import Protocol

import torch

from safecli.agents.learner import QLearner
from safecli.core.layout import FINAL_BEST  # noqa: F401  (the phase of its rows)


class CheckpointObserver(Protocol):
    """What the job calls at every checkpoint. Its state rides along in the job's
    checkpoint file under ``key``, so a resumed job goes on where it stopped."""

    key: str

    def on_evaluation(self, seed_index: int, step: int, stage: int, result: dict) -> None:
        """One seed's frozen-policy evaluation at this checkpoint (its summary)."""

    def on_checkpoint(self, step: int, train_rows: list[dict]) -> None:
        """Every seed evaluated (``train_rows``, one per seed, not yet stored); the
        resumable state is saved right after."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, sd: dict) -> None: ...


def observers(trainer, train, algo) -> list[CheckpointObserver]:
    """The observers a run's settings ask for (``deploy_best``, ``stage1_best_mask``)."""
    found = [
        tracker(trainer, train.deploy_best),
        stage1_mask_tracker(trainer, algo.stage1_best_mask),
    ]
    return [o for o in found if o is not None]


def best_of(found: list[CheckpointObserver]) -> BestCheckpoint | None:
    """The best-checkpoint tracker among a run's observers, if it has one."""
    return next((o for o in found if isinstance(o, BestCheckpoint)), None)


def deployed_learners(trainer) -> dict[str, QLearner]:
    """The networks a trainer's deployed policy reads (Q, and P_safe where it masks)."""
    return {k: v for k, v in vars(trainer).items() if isinstance(v, QLearner)}


def tracker(trainer, enabled: bool) -> BestCheckpoint | None:
    """A tracker where ``deploy_best`` is on and the trainer has networks to keep."""
    return BestCheckpoint(trainer) if enabled and deployed_learners(trainer) else None


class _BestSoFar:
    """Per seed: the step, score and online weights of the best checkpoint seen so far in
    one training stage (a later checkpoint wins ties), resumable. The two trackers below
    differ in which networks they keep, what they score and what they do with the winner."""

    score_key = "scores"  # the scores' name in the job's checkpoint file

    def __init__(self, learners: dict[str, QLearner], n: int, stage: int):
        self.learners = learners
        self.stage = stage
        self.steps: list[int | None] = [None] * n
        self.scores: list[float | None] = [None] * n
        self.params = {k: torch.zeros_like(v.online.flat) for k, v in learners.items()}

    def _consider(self, seed_index: int, step: int, stage: int, score: float | None) -> None:
        if stage != self.stage or score is None:
            return
        best = self.scores[seed_index]
        if best is not None and score < best:
            return
        self.steps[seed_index], self.scores[seed_index] = step, float(score)
        for k, learner in self.learners.items():
            self.params[k][seed_index].copy_(learner.online.flat[seed_index])

    # ---- resumable: rides along in the job's checkpoint file ----
    def state_dict(self) -> dict:
        return {
            "steps": [-1 if s is None else s for s in self.steps],
            self.score_key: [float("nan") if r is None else r for r in self.scores],
            "params": {k: v.clone() for k, v in self.params.items()},
        }

    def load_state_dict(self, sd: dict) -> None:
        self.steps = [None if s < 0 else int(s) for s in sd["steps"]]
        pairs = zip(self.steps, sd[self.score_key], strict=True)
        self.scores = [None if s is None else float(r) for s, r in pairs]
        for k, v in sd["params"].items():
            self.params[k].copy_(v)


class BestCheckpoint(_BestSoFar):
    """Per seed: the best checkpoint's step, its evaluation return, its online weights."""

    key = "best"
    score_key = "returns"

    def __init__(self, trainer):
        # For Two-DQN only its last stage counts (stage 1's policy is argmax P_safe).
        super().__init__(deployed_learners(trainer), trainer.n, trainer.stages()[-1].number)
        self.trainer = trainer

    @property
    def returns(self) -> list[float | None]:
        return self.scores

    def observe(self, seed_index: int, step: int, stage: int, eval_return: float | None):
        """Consider the trainer's current networks of one seed (call at a checkpoint)."""
        self._consider(seed_index, step, stage, eval_return)

    def on_evaluation(self, seed_index: int, step: int, stage: int, result: dict) -> None:
        self.observe(seed_index, step, stage, result["return_mean"])

    def on_checkpoint(self, step: int, train_rows: list[dict]) -> None:
        pass  # the winners stay aside until the final evaluation

    @contextmanager
    def deployed(self, seed_index: int):
        """The trainer with seed ``seed_index``'s best weights in place, restored after."""
        saved = {k: v.online.flat[seed_index].clone() for k, v in self.learners.items()}
        try:
            for k, learner in self.learners.items():
                learner.online.flat[seed_index].copy_(self.params[k][seed_index])
            yield self.trainer
        finally:
            for k, learner in self.learners.items():
                learner.online.flat[seed_index].copy_(saved[k])

    def evaluate(self, seed_index: int, run_eval: Callable[[], dict]) -> dict | None:
        """``run_eval()`` (an evaluation of the trainer's deployed policy for this seed)
        with the best weights in place, plus ``best_step``; None if no checkpoint counted."""
        if self.steps[seed_index] is None:
            return None
        with self.deployed(seed_index):
            result = run_eval()
        return {**result, "best_step": self.steps[seed_index]}


def stage1_mask_tracker(trainer, enabled: bool) -> BestStage1Mask | None:
    """A tracker where ``stage1_best_mask`` is on and the trainer has a stage-1 P_safe."""
    has_stage1 = len(trainer.stages()) > 1 and isinstance(getattr(trainer, "p", None), QLearner)
    return BestStage1Mask(trainer) if enabled and has_stage1 else None


class BestStage1Mask(_BestSoFar):
    """Two-DQN's mask from its best stage-1 checkpoint instead of stage 1's last iterate.

    Stage 1's checkpoint evaluations run the safest policy, argmax P_safe, so their goal
    rate estimates what P_safe is learned to maximise: the probability of reaching the goal
    without an unsafe state. Per seed this keeps the online P_safe weights of the stage-1
    checkpoint with the highest goal rate (a later one wins ties) and, at the stage
    boundary, puts them in place before stage 2 starts and before the boundary's state is
    saved (so a resumed run and every θ sharing the stage-1 file get the same mask). A seed
    whose best checkpoint is the last one is left untouched, bit for bit. P_safe's target
    network is left alone: stage 2 never reads it.
    """

    key = "best_mask"
    score_key = "goal_rates"

    def __init__(self, trainer):
        stage1 = trainer.stages()[0]
        super().__init__({"p": trainer.p}, trainer.n, stage1.number)
        self.boundary = stage1.steps  # the step of stage 1's last checkpoint

    @property
    def goal_rates(self) -> list[float | None]:
        return self.scores

    def observe(self, seed_index: int, step: int, stage: int, result: dict) -> None:
        """Consider seed ``seed_index``'s current P_safe (call at a stage-1 checkpoint)."""
        episodes = result.get("episodes")
        self._consider(seed_index, step, stage, result["goal"] / episodes if episodes else None)

    def on_evaluation(self, seed_index: int, step: int, stage: int, result: dict) -> None:
        self.observe(seed_index, step, stage, result)

    def on_checkpoint(self, step: int, train_rows: list[dict]) -> None:
        """At the stage boundary: stage 2's mask in place before the state is saved; the
        boundary's checkpoint rows (the last iterate's) name the step each seed uses."""
        if step != self.boundary:
            return
        for row, mask_step in zip(train_rows, self.restore(step), strict=True):
            row["extra_json"] = json.dumps({"stage2_mask_from_step": mask_step})

    def restore(self, step: int) -> list[int | None]:
        """At the stage boundary ``step``: each seed's P_safe from its best checkpoint.
        Returns, per seed, the step whose weights now mask stage 2 (None: no checkpoint)."""
        online = self.learners["p"].online.flat
        for i, best_step in enumerate(self.steps):
            if best_step is not None and best_step != step:
                online[i].copy_(self.params["p"][i])
        return list(self.steps)
