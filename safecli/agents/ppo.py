"""sb3-contrib's MaskablePPO as a runner algorithm: plain, VI-shielded, and shielded by a
learned P_safe (docs/BENCHMARK_METHODS.md).

- ``ppo``: MaskablePPO with every action allowed, which is PPO.
- ``ppo-vi-shield``: MaskablePPO on `PSafeMaskWrapper` with the domain's value-iteration
  P_safe: it samples (and finally acts) only among ``{a : P_safe(s, a) ≥ θ}``,
  ``{argmax_a P_safe}`` where that set is empty.
- ``ppo-learned-shield``: Two-DQN's stage 1 exactly (the same P_safe learner and settings;
  its state at the stage boundary is a Two-DQN stage-1 file, shared with Two-DQN), then
  MaskablePPO masked by that frozen P_safe. Samples: stage-1 steps + PPO steps.

Seeds: one MaskablePPO per seed, each with its own `TrainingEnv` (the seed's environment
generator) and ``seed=`` (SB3's ``set_random_seed``). SB3 draws from the process-wide torch,
numpy and ``random`` generators, so each seed keeps its own copy of their states and puts
it in place around its own training: a seed's numbers do not depend on the others in its
job. Training goes in chunks of ``checkpoint_every`` env steps (``learn(...,
reset_num_timesteps=False)``), each chunk a whole number of PPO rollouts
(``checkpoint_every`` and ``train_steps`` are multiples of ``ppo_n_steps``), so a chunk ends
right after an update with an empty rollout buffer. A checkpoint's state — each seed's
policy and optimizer parameters, its last observation, step and update counters, the three
generator states and its env (simulator, generator, running episode, episode log) — then is
everything the next chunk reads, and a resumed run equals an uninterrupted one bit for bit
(tests/test_ppo.py). The learning rate and clip range are constants, so SB3's "progress
remaining", which a chunked ``learn`` reckons per call, changes nothing.
"""

from __future__ import annotations

import dataclasses
import random
from dataclasses import dataclass

import numpy as np
import torch

from safecli.agents.loop import Checkpoint, Stage
from safecli.agents.mask_wrapper import PSafeMaskWrapper
from safecli.agents.ppo_env import AllActions, MaskLog, TrainingEnv
from safecli.agents.two_stage import TwoDQN
from safecli.config import check_rollouts
from safecli.core import timing
from safecli.core.masking import allowed_actions, fallback_fired


@dataclass(frozen=True)
class PPOStage:
    number: int
    steps: int


def _global_rng_state() -> dict:
    """The process-wide generators SB3 draws from, as tensors and numbers."""
    np_state = np.random.get_state(legacy=False)
    version, words, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy_key": torch.from_numpy(np_state["state"]["key"].astype(np.int64)),
        "numpy_pos": int(np_state["state"]["pos"]),
        "numpy_gauss": [int(np_state["has_gauss"]), float(np_state["gauss"])],
        "random": [int(version), torch.tensor(words, dtype=torch.int64), gauss],
    }


def _set_global_rng_state(sd: dict) -> None:
    torch.set_rng_state(sd["torch"])
    has_gauss, gauss = sd["numpy_gauss"]
    np.random.set_state(
        {
            "bit_generator": "MT19937",
            "state": {"key": sd["numpy_key"].numpy().astype(np.uint32), "pos": sd["numpy_pos"]},
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        }
    )
    version, words, gauss = sd["random"]
    random.setstate((int(version), tuple(int(w) for w in words.tolist()), gauss))


class _Seed:
    """One seed's env, MaskablePPO model and generator states."""

    def __init__(self, trainer: MaskablePPOTrainer, index: int):
        from sb3_contrib import MaskablePPO
        from stable_baselines3.common.vec_env import DummyVecEnv

        t, a = trainer.hp, trainer.algo
        seed = trainer.seeds[index]
        self.env = TrainingEnv(trainer.domain, t.options, seed, trainer.gamma, t.reward_scale)
        p_safe = trainer.p_safe_of(index)
        self.shield = None if p_safe is None else PSafeMaskWrapper(self.env, p_safe, trainer.theta)
        wrapped = AllActions(self.env) if self.shield is None else MaskLog(self.shield)
        # SB3's seed= reseeds the process-wide generators: the caller's are put back.
        with _rng_state_guard():
            self.model = MaskablePPO(
                "MlpPolicy",
                DummyVecEnv([lambda: wrapped]),  # a VecEnv: SB3 adds no Monitor
                learning_rate=a.ppo_lr,
                n_steps=a.ppo_n_steps,
                batch_size=a.ppo_batch_size,
                n_epochs=a.ppo_n_epochs,
                gamma=trainer.gamma,
                policy_kwargs={"net_arch": {"pi": list(t.hidden), "vf": list(t.hidden)}},
                seed=seed,
                device="cpu",
                verbose=0,
            )
            self.rng = _global_rng_state()

    def learn(self, steps: int) -> None:
        with _rng_state_guard():
            _set_global_rng_state(self.rng)
            self.model.learn(total_timesteps=steps, reset_num_timesteps=False)
            self.rng = _global_rng_state()

    def state(self) -> dict:
        m = self.model
        return {
            "policy": m.policy.state_dict(),
            "optimizer": m.policy.optimizer.state_dict(),
            "last_obs": None if m._last_obs is None else torch.from_numpy(m._last_obs.copy()),
            "last_episode_starts": torch.from_numpy(np.asarray(m._last_episode_starts).copy()),
            "num_timesteps": int(m.num_timesteps),
            "n_updates": int(m._n_updates),
            "rng": self.rng,
            "env": self.env.state(),
        }

    def load_state(self, sd: dict) -> None:
        m = self.model
        m.policy.load_state_dict(sd["policy"])
        m.policy.optimizer.load_state_dict(sd["optimizer"])
        m._last_obs = None if sd["last_obs"] is None else sd["last_obs"].numpy().copy()
        m._last_episode_starts = sd["last_episode_starts"].numpy().copy()
        m.num_timesteps = int(sd["num_timesteps"])
        m._n_updates = int(sd["n_updates"])
        self.rng = sd["rng"]
        self.env.load_state(sd["env"])
        if self.shield is not None and m._last_obs is not None:  # its mask reads the last obs
            self.shield._obs = m._last_obs[0].copy()


class _rng_state_guard:
    """Leaves the process-wide generators as it found them."""

    def __enter__(self):
        self.saved = _global_rng_state()

    def __exit__(self, *exc):
        _set_global_rng_state(self.saved)


class MaskablePPOTrainer:
    """``ppo``: MaskablePPO with every action allowed (PPO). Subclasses supply a P_safe."""

    name = "ppo"
    kept_mask: str | None = None  # the kept policy's mask kind (runner/policies.py)

    def __init__(self, domain, train, algo, theta, seeds, *, mask_source=None):
        if train.deploy_best:
            raise ValueError(f"{self.name} does not support deploy_best")
        # The PPO methods use the paper's absolute rule θ (the mask wrapper's) only.
        self.algo = dataclasses.replace(algo, mask_rule="absolute")
        self.domain, self.hp, self.theta = domain, train, theta
        self.seeds = list(seeds)
        self.n = len(self.seeds)
        self.gamma = train.gamma if train.gamma is not None else domain.gamma
        self.mask_source = mask_source
        check_rollouts(domain.name, self.name, train, algo)  # a checkpoint ends a rollout
        self.global_step = 0
        self._ppo = [_Seed(self, i) for i in range(self.n)]

    # ---- what a subclass changes ---------------------------------------------------------
    def p_safe_of(self, seed_index: int):
        """P_safe of seed ``seed_index``'s training env, ``(obs, state) → float[A]``, or None."""
        return None

    def p_safe_rows(self, seed_index: int, obs: np.ndarray, state: dict) -> np.ndarray | None:
        """``float[B, A]``: the same P_safe for a batch of evaluation rows, or None."""
        return None

    # ---- the Trainer contract ------------------------------------------------------------
    def ppo_stage(self) -> PPOStage:
        return PPOStage(len(self.stages()), self.hp.train_steps)

    def stages(self) -> list:
        return [PPOStage(1, self.hp.train_steps)]

    @property
    def ppo_start(self) -> int:
        """Env steps before PPO's stage (a learned shield's stage 1)."""
        return 0

    def train(self, on_checkpoint) -> None:
        stage = self.ppo_stage()
        end = self.ppo_start + stage.steps
        every = self.hp.checkpoint_every
        while self.global_step < end:
            chunk = min(every, end - self.global_step)
            t0 = timing.now()
            for seed in self._ppo:
                seed.learn(chunk)
            # The loop's own time, without the checkpoint's evaluations and writes (as
            # SeedBatchTrainer's: `run --dry-run` learns per-step rates from it).
            timing.TOTALS.add_train(timing.elapsed(t0), chunk)
            self.global_step += chunk
            rollout = [seed.env.take_log().summary() for seed in self._ppo]
            on_checkpoint(
                Checkpoint(
                    step=self.global_step,
                    stage=stage.number,
                    rollout=rollout,
                    policy=self.deployed_policy,
                    state=self.state_dict,
                    is_last=self.global_step == end,
                )
            )

    def deployed_policy(self, seed_index: int, obs: np.ndarray, state: dict):
        """Seed ``seed_index``'s deterministic policy: argmax of its action logits over the
        mask of training (every action for plain PPO)."""
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        p = self.p_safe_rows(seed_index, obs, state)
        allowed = None if p is None else allowed_actions(p, self.theta)
        model = self._ppo[seed_index].model
        actions, _ = model.predict(obs, deterministic=True, action_masks=allowed)
        info = {}
        if p is not None:
            info = {
                "fallback": fallback_fired(p, self.theta),
                "removed": p.shape[-1] - allowed.sum(-1),
            }
        return np.asarray(actions, dtype=np.int64), info

    def ppo_state(self) -> dict:
        return {"seeds": list(self.seeds), "per_seed": [s.state() for s in self._ppo]}

    def load_ppo_state(self, sd: dict) -> None:
        if list(sd["seeds"]) != self.seeds:
            raise ValueError("checkpoint belongs to other seeds")
        for seed, st in zip(self._ppo, sd["per_seed"], strict=True):
            seed.load_state(st)

    def state_dict(self) -> dict:
        return {"seeds": list(self.seeds), "global_step": self.global_step, "ppo": self.ppo_state()}

    def load_state_dict(self, sd: dict) -> None:
        if list(sd["seeds"]) != self.seeds:
            raise ValueError("checkpoint belongs to other seeds")
        self.load_ppo_state(sd["ppo"])
        self.global_step = int(sd["global_step"])

    # ---- the kept policy -----------------------------------------------------------------
    def kept_actor(self, seed_index: int) -> dict:
        """Seed ``seed_index``'s actor as plain tensors: the policy MLP's layers and the
        action head, in order, and the activation between them (runner/policies.py)."""
        policy = self._ppo[seed_index].model.policy
        linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
        linears.append(policy.action_net)
        return {
            "weights": [m.weight.detach().clone() for m in linears],
            "biases": [m.bias.detach().clone() for m in linears],
            "activation": policy.activation_fn.__name__.lower(),
        }


class MaskablePPOVIShield(MaskablePPOTrainer):
    """``ppo-vi-shield``: masked by the domain's value-iteration P_safe (the runner's
    ``mask_source``, as for VI-DQN)."""

    name = "ppo-vi-shield"
    kept_mask = "groundtruth"

    def p_safe_of(self, seed_index: int):
        solution = self.mask_source
        if solution is None:
            raise ValueError(f"{self.name} needs the domain's value-iteration model")
        return lambda obs, state: solution.p_safe(state)[0]

    def p_safe_rows(self, seed_index, obs, state):
        return np.asarray(self.mask_source.p_safe(state), dtype=np.float64)


class _SafetyStage(TwoDQN):
    """Two-DQN with its first stage only: the learned shield's P_safe."""

    def stages(self) -> list[Stage]:
        return super().stages()[:1]


class MaskablePPOLearnedShield(MaskablePPOTrainer):
    """``ppo-learned-shield``: Two-DQN's stage 1, then MaskablePPO masked by its P_safe."""

    name = "ppo-learned-shield"
    kept_mask = "network"

    def __init__(self, domain, train, algo, theta, seeds, *, mask_source=None):
        if algo.stage1_best_mask:
            raise ValueError(f"{self.name} does not support stage1_best_mask")
        if algo.safety_horizon != "eventually":
            raise ValueError(f"{self.name} supports safety_horizon = 'eventually' only")
        # Stage 1 exactly as Two-DQN's (the deploy shield does the same): no stored
        # next-state masks, which only a masked DQN target reads.
        stage1_algo = dataclasses.replace(algo, mask_bellman=False)
        self.stage1 = _SafetyStage(domain, train, stage1_algo, theta, seeds)
        super().__init__(domain, train, algo, theta, seeds, mask_source=mask_source)

    @property
    def p(self):
        """The frozen P_safe network (kept policies and report arrays read it)."""
        return self.stage1.p

    @property
    def ppo_start(self) -> int:
        return self.stage1.stages()[0].steps

    def stages(self) -> list:
        return [*self.stage1.stages(), PPOStage(2, self.hp.train_steps)]

    def _p_values(self, seed_index: int, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]
        with torch.no_grad():
            return self.stage1.p.values(x, slice(seed_index, seed_index + 1))[0].numpy()

    def p_safe_of(self, seed_index: int):
        return lambda obs, state: self._p_values(seed_index, obs[None])[0]

    def p_safe_rows(self, seed_index, obs, state):
        return self._p_values(seed_index, obs)

    def train(self, on_checkpoint) -> None:
        if self.global_step < self.ppo_start:
            self.stage1.train(on_checkpoint)  # its checkpoints carry its own state
            self.global_step = self.stage1.global_step
        super().train(on_checkpoint)

    def deployed_policy(self, seed_index: int, obs: np.ndarray, state: dict):
        if self.global_step <= self.ppo_start:  # stage 1's policy: argmax P_safe
            return self.stage1.deployed_policy(seed_index, obs, state)
        return super().deployed_policy(seed_index, obs, state)

    def state_dict(self) -> dict:
        # Two-DQN's state, so the stage-boundary file is a Two-DQN stage-1 file; PPO's
        # state once PPO has trained.
        sd = self.stage1.state_dict()
        if self.global_step > self.ppo_start:
            sd["global_step"] = self.global_step
            sd["ppo"] = self.ppo_state()
        return sd

    def load_state_dict(self, sd: dict) -> None:
        ppo = sd.get("ppo")
        stage1 = {**sd, "global_step": min(int(sd["global_step"]), self.ppo_start)}
        self.stage1.load_state_dict(stage1)
        if ppo is not None:
            self.load_ppo_state(ppo)
        self.global_step = int(sd["global_step"])
