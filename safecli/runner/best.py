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
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager

import torch

from safecli.agents.learner import QLearner

FINAL_BEST = "final_best"


def deployed_learners(trainer) -> dict[str, QLearner]:
    """The networks a trainer's deployed policy reads (Q, and P_safe where it masks)."""
    return {k: v for k, v in vars(trainer).items() if isinstance(v, QLearner)}


def tracker(trainer, enabled: bool) -> BestCheckpoint | None:
    """A tracker where ``deploy_best`` is on and the trainer has networks to keep."""
    return BestCheckpoint(trainer) if enabled and deployed_learners(trainer) else None


class BestCheckpoint:
    """Per seed: the best checkpoint's step, its evaluation return, its online weights."""

    def __init__(self, trainer):
        self.trainer = trainer
        self.learners = deployed_learners(trainer)
        self.last_stage = trainer.stages()[-1].number
        n = trainer.n
        self.steps: list[int | None] = [None] * n
        self.returns: list[float | None] = [None] * n
        self.params = {k: torch.zeros_like(v.online.flat) for k, v in self.learners.items()}

    def observe(self, seed_index: int, step: int, stage: int, eval_return: float | None):
        """Consider the trainer's current networks of one seed (call at a checkpoint)."""
        if stage != self.last_stage or eval_return is None:
            return
        best = self.returns[seed_index]
        if best is not None and eval_return < best:
            return
        self.steps[seed_index], self.returns[seed_index] = step, float(eval_return)
        for k, learner in self.learners.items():
            self.params[k][seed_index].copy_(learner.online.flat[seed_index])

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

    # ---- resumable: rides along in the job's checkpoint file ----
    def state_dict(self) -> dict:
        return {
            "steps": [-1 if s is None else s for s in self.steps],
            "returns": [float("nan") if r is None else r for r in self.returns],
            "params": {k: v.clone() for k, v in self.params.items()},
        }

    def load_state_dict(self, sd: dict) -> None:
        self.steps = [None if s < 0 else int(s) for s in sd["steps"]]
        pairs = zip(self.steps, sd["returns"], strict=True)
        self.returns = [None if s is None else float(r) for s, r in pairs]
        for k, v in sd["params"].items():
            self.params[k].copy_(v)


def stage1_mask_tracker(trainer, enabled: bool) -> BestStage1Mask | None:
    """A tracker where ``stage1_best_mask`` is on and the trainer has a stage-1 P_safe."""
    has_stage1 = len(trainer.stages()) > 1 and isinstance(getattr(trainer, "p", None), QLearner)
    return BestStage1Mask(trainer) if enabled and has_stage1 else None


class BestStage1Mask:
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

    def __init__(self, trainer):
        self.learner: QLearner = trainer.p
        self.first_stage = trainer.stages()[0].number
        n = trainer.n
        self.steps: list[int | None] = [None] * n
        self.goal_rates: list[float | None] = [None] * n
        self.params = torch.zeros_like(self.learner.online.flat)

    def observe(self, seed_index: int, step: int, stage: int, result: dict) -> None:
        """Consider seed ``seed_index``'s current P_safe (call at a stage-1 checkpoint)."""
        if stage != self.first_stage or not result.get("episodes"):
            return
        rate = result["goal"] / result["episodes"]
        best = self.goal_rates[seed_index]
        if best is not None and rate < best:
            return
        self.steps[seed_index], self.goal_rates[seed_index] = step, float(rate)
        self.params[seed_index].copy_(self.learner.online.flat[seed_index])

    def restore(self, step: int) -> list[int | None]:
        """At the stage boundary ``step``: each seed's P_safe from its best checkpoint.
        Returns, per seed, the step whose weights now mask stage 2 (None: no checkpoint)."""
        for i, best_step in enumerate(self.steps):
            if best_step is not None and best_step != step:
                self.learner.online.flat[i].copy_(self.params[i])
        return list(self.steps)

    # ---- resumable: rides along in the job's checkpoint file ----
    def state_dict(self) -> dict:
        return {
            "steps": [-1 if s is None else s for s in self.steps],
            "goal_rates": [float("nan") if r is None else r for r in self.goal_rates],
            "params": self.params.clone(),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.steps = [None if s < 0 else int(s) for s in sd["steps"]]
        pairs = zip(self.steps, sd["goal_rates"], strict=True)
        self.goal_rates = [None if s is None else float(r) for s, r in pairs]
        self.params.copy_(sd["params"])
