"""The speed peer a throughput-minded researcher would pick: a DQN written the purejaxrl
way — environment, replay buffer and update in one `jax.lax.scan`, vmapped over seeds,
compiled once by XLA, no Python per step.

Same task as `train_throughput.py`: Continuum World (shared/specs/continuum.md: unit
moves plus N(0, 0.5²) noise, four discs of radius 0.5, 100-step time limit as a
bootstrapped truncation, γ = 0.95), MLP 64-64 (ReLU), batch 64, one gradient step per
env step after 1 000, hard target copy every 500, Adam 1e-3, Huber loss, gradient norm
clipped at 10, 50 000-transition buffer, ε 1 → 0.01 over half the budget.

Starts inside a disc are re-drawn (safecli counts them apart instead; for throughput the
difference is one extra draw in 3 % of resets). One thread: XLA's CPU client is told to
use a single intra-op thread before jax is imported, so the figures compare like with
like against our one-torch-thread trainer.

Prints one JSON object per measurement (compile time and steady-state rate apart) and,
last, a summary with `jax_1seed_steps_per_s`, `jax_8seeds_aggregate_steps_per_s`,
`jax_32seeds_aggregate_steps_per_s`. Needs the `[bench]` extra (jax, optax). Never asserts.

    python benchmarks/jax_peer.py [--steps 20000] [--seeds 1,8,32]
"""

from __future__ import annotations

import os

# Before jax loads: one CPU thread for XLA's kernels and its Eigen pool.
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402

# --- the environment (Continuum World, one row; vmap gives the batch) -------------------
ACTIONS = jnp.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
CENTRES = jnp.array([[3.5, 2.5], [3.5, 5.5], [8.5, 2.5], [7.5, 7.5]])
REWARDS = jnp.array([-10.0, -5.0, 10.0, 3.0])
RADIUS2 = 0.25
MAX_STEPS = 100
GAMMA = 0.95


def _in_disc(pos):
    inside = ((pos - CENTRES) ** 2).sum(-1) <= RADIUS2
    return inside.any(), jnp.argmax(inside)


def env_reset(key):
    def redraw(carry):
        k, _ = carry
        k, sub = jax.random.split(k)
        return k, jax.random.uniform(sub, (2,), minval=0.0, maxval=10.0)

    key, sub = jax.random.split(key)
    first = jax.random.uniform(sub, (2,), minval=0.0, maxval=10.0)
    _, pos = jax.lax.while_loop(lambda c: _in_disc(c[1])[0], redraw, (key, first))
    return pos


def env_step(key, pos, t, action):
    k_noise, k_reset = jax.random.split(key)
    new = pos + ACTIONS[action] + 0.5 * jax.random.normal(k_noise, (2,))
    hit, which = _in_disc(new)
    reward = jnp.where(hit, REWARDS[which], 0.0)
    t = t + 1
    truncated = (t >= MAX_STEPS) & ~hit
    done = hit | truncated
    reset_pos = env_reset(k_reset)
    next_pos = jnp.where(done, reset_pos, new)
    next_t = jnp.where(done, 0, t)
    # `new` is the transition's s'; the next observation after an auto-reset is `next_pos`.
    return next_pos, next_t, new, reward, hit


def observe(pos):
    return (pos - 5.0) / 5.0


# --- the Q network (plain jax: two hidden layers of 64, ReLU) ---------------------------
def init_mlp(key, sizes):
    params = []
    layers = list(zip(sizes, sizes[1:], strict=False))
    for k, (n_in, n_out) in zip(jax.random.split(key, len(layers)), layers, strict=True):
        bound = 1.0 / jnp.sqrt(n_in)  # torch.nn.Linear's default
        kw, kb = jax.random.split(k)
        params.append(
            (
                jax.random.uniform(kw, (n_in, n_out), minval=-bound, maxval=bound),
                jax.random.uniform(kb, (n_out,), minval=-bound, maxval=bound),
            )
        )
    return params


def mlp(params, x):
    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


# --- one seed's whole training run --------------------------------------------------------
def make_train(
    steps,
    *,
    buffer_size=50_000,
    batch=64,
    learning_starts=1000,
    target_update=500,
    lr=1e-3,
    eps_end=0.01,
    eps_fraction=0.5,
):
    optimiser = optax.chain(optax.clip_by_global_norm(10.0), optax.adam(lr))
    eps_steps = eps_fraction * steps

    def td_loss(params, target, obs, act, rew, next_obs, terminal):
        q = jnp.take_along_axis(mlp(params, obs), act[:, None], axis=1)[:, 0]
        q_next = mlp(target, next_obs).max(-1)
        y = rew + GAMMA * (1.0 - terminal) * jax.lax.stop_gradient(q_next)
        return optax.huber_loss(q, y).mean()

    def update(params, target, opt_state, sample):
        grads = jax.grad(td_loss)(params, target, *sample)
        updates, opt_state = optimiser.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    def step(carry, i):
        params, target, opt_state, buf, pos, t, key = carry
        key, k_eps, k_rand, k_env, k_batch = jax.random.split(key, 5)
        obs = observe(pos)
        eps = jnp.maximum(eps_end, 1.0 - (1.0 - eps_end) * i / eps_steps)
        greedy = jnp.argmax(mlp(params, obs))
        action = jnp.where(
            jax.random.uniform(k_eps) < eps, jax.random.randint(k_rand, (), 0, 4), greedy
        )
        next_pos, next_t, s_prime, reward, terminal = env_step(k_env, pos, t, action)
        slot = i % buffer_size
        buf = {
            "obs": buf["obs"].at[slot].set(obs),
            "act": buf["act"].at[slot].set(action),
            "rew": buf["rew"].at[slot].set(reward),
            "next_obs": buf["next_obs"].at[slot].set(observe(s_prime)),
            "terminal": buf["terminal"].at[slot].set(terminal.astype(jnp.float32)),
        }
        # The minibatch is gathered outside the branch so the cond carries 64 rows, not
        # the whole buffer (a buffer inside a branch can be copied on every step).
        idx = jax.random.randint(k_batch, (batch,), 0, jnp.minimum(i + 1, buffer_size))
        sample = tuple(buf[k][idx] for k in ("obs", "act", "rew", "next_obs", "terminal"))
        params, opt_state = jax.lax.cond(
            i >= learning_starts,
            lambda: update(params, target, opt_state, sample),
            lambda: (params, opt_state),
        )
        target = jax.lax.cond((i + 1) % target_update == 0, lambda: params, lambda: target)
        return (params, target, opt_state, buf, next_pos, next_t, key), reward

    def train(key):
        k_init, k_reset, key = jax.random.split(key, 3)
        params = init_mlp(k_init, (2, 64, 64, 4))
        buf = {
            "obs": jnp.zeros((buffer_size, 2)),
            "act": jnp.zeros((buffer_size,), jnp.int32),
            "rew": jnp.zeros((buffer_size,)),
            "next_obs": jnp.zeros((buffer_size, 2)),
            "terminal": jnp.zeros((buffer_size,)),
        }
        carry = (params, params, optimiser.init(params), buf, env_reset(k_reset), jnp.int32(0), key)
        carry, rewards = jax.lax.scan(step, carry, jnp.arange(steps))
        return carry[0], rewards.sum()

    return train


@partial(jax.jit, static_argnames=("steps", "n_seeds"))
def train_seeds(key, steps, n_seeds):
    return jax.vmap(make_train(steps))(jax.random.split(key, n_seeds))


def measure(steps: int, n_seeds: int) -> dict:
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    compiled = train_seeds.lower(key, steps, n_seeds).compile()
    compile_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    params, total_reward = compiled(key)
    jax.block_until_ready(params)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "impl": "jax-peer",
        "seeds": n_seeds,
        "steps": steps,
        "compile_seconds": round(compile_s, 2),
        "seconds": dt,
        # CPU seconds too: on a loaded machine wall time overstates a one-thread run's cost.
        "cpu_seconds": cpu,
        "aggregate_steps_per_s": steps * n_seeds / dt,
        "aggregate_steps_per_cpu_s": steps * n_seeds / cpu,
        "mean_training_reward": float(total_reward.mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--seeds", default="1,8,32", help="comma list of seed counts")
    args = ap.parse_args()
    summary = {"steps": args.steps, "jax": jax.__version__, "xla_flags": os.environ["XLA_FLAGS"]}
    for n in (int(x) for x in args.seeds.split(",")):
        m = measure(args.steps, n)
        print(json.dumps(m), flush=True)
        name = "jax_1seed_steps_per_s" if n == 1 else f"jax_{n}seeds_aggregate_steps_per_s"
        summary[name] = round(m["aggregate_steps_per_s"], 1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
