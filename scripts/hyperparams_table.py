"""Print the paper preset's per-domain hyperparameters as a Markdown table (for the docs).

python scripts/hyperparams_table.py > docs/HYPERPARAMETERS.md
"""

from __future__ import annotations

import dataclasses
import typing

from safecli.algorithms import ALGORITHMS, KNOB_BLOCKS, algo_fields
from safecli.config import AlgoSettings, TrainSettings, default_config_path, load_experiments
from safecli.core.bounds import bounds

DOMAINS = ["subhunt", "continuum", "navigation", "urban"]


# Where the paper is silent or ambiguous, what `paper` does; every departure from what the
# paper states is listed. Each choice is the same for every algorithm of a domain.
READINGS = """
## The paper's method: readings and departures

`paper` is the method as the paper states it. Where it is silent, a choice is made once
per domain and shared by every algorithm of that domain; where it is ambiguous, one
reading is taken and the other is a switch.

Readings:

- **Joint-DQN's "with probability β"** (`beta_action`). §5.2: "the action candidates are
  the entire action space with probability β, and the masked action set with probability
  1 − β", then the exploration strategy (ε-greedy on Q) among the candidates; Algorithm 4:
  "with probability β, choose action a_j ∈ A randomly". `paper` takes §5.2's reading
  (`candidates`); `beta_action = "uniform"` is Algorithm 4's, for an ablation. Measured
  (`safecli sweep D --param beta_action --values candidates,uniform --algos joint-dqn
  --seed 0-4 --preset paper`, then `safecli report paired`; design seeds 0–4, 10 000 test
  episodes each, commit d8d101e, 2-core Intel Xeon @ 2.60 GHz): the uniform reading makes
  training less safe — unsafe training episodes +0.54 pp [+0.08, +1.00] on Continuum
  World and +6.76 pp [+5.51, +8.02] on Sub Hunt (paired, 95 % t intervals over the 5
  seeds) — while at test the two readings do not differ measurably (Δ unsafe −0.06 pp
  [−0.26, +0.13] and −0.75 pp [−2.82, +1.31]; Δ return −0.01 [−0.45, +0.43] and +1.12
  [−7.23, +9.46]). `paper` keeps §5.2's reading.
- **γ_safe** rises linearly from γ to 1 over the whole stage (Algorithm 2: i / M);
  Joint-DQN, for which the paper gives no schedule, uses the same one over its budget.
- **ε of the safety learner**: 1 → 0.05 over half the stage (Algorithm 2: min(2i/M, 1)).
- **The fallback** where no action reaches θ is argmax P_safe (Algorithm 1).

Choices where the paper is silent (per domain, shared by every algorithm): network
widths, learning rate, batch and buffer sizes, target-update period, gradient clipping,
ε schedule of the reward learner, training budget, checkpoint and evaluation sizes, and
on Navigation a reward scale of 0.01 for learning only (Table above). The paper states
none of these.

Departures: none in `paper`. The switches that measured better on design seeds
(Sub Hunt's masked Bellman target, cross-entropy P_safe loss, a longer stage 1 and a
shorter β, γ_safe at 1 after half the budget, the deploy rules, …) are in the `strong`
preset, each with the seeds it was chosen on (experiments.toml, docs/DESIGN_NOTES.md).
"""


def main() -> None:
    exp = load_experiments(default_config_path())
    rows = {d: dataclasses.asdict(exp.train_settings(d, "paper")) for d in DOMAINS}
    print("# Hyperparameters of the `paper` preset\n")
    print("Generated from `experiments.toml` by `scripts/hyperparams_table.py`; the file is")
    print("the source of truth. Steps are environment steps; one gradient step per env step")
    print("after `learning_starts`; Two-DQN spends `train_steps` on each of its two stages.\n")
    keys = [k for k in rows[DOMAINS[0]] if k != "options"]
    print("| setting | " + " | ".join(DOMAINS) + " |")
    print("|---|" + "---|" * len(DOMAINS))
    for k in keys:
        vals = []
        for d in DOMAINS:
            v = rows[d][k]
            v = "domain's" if v is None else ", ".join(map(str, v)) if isinstance(v, tuple) else v
            vals.append(str(v))
        print(f"| `{k}` | " + " | ".join(vals) + " |")
    print_own_training(exp, rows)
    print("\n## Algorithm knobs (every domain, unless overridden below)\n")
    print("| algorithm | settings |")
    print("|---|---|")
    base = {algo: exp.algo_settings("__none__", algo, "paper") for algo in algo_fields()}
    for algo, fields in algo_fields().items():
        text = ", ".join(f"`{f}` = {getattr(base[algo], f)}" for f in fields) or "—"
        print(f"| {algo} | {text} |")
    print("\n## Per-domain overrides of the algorithm knobs\n")
    print("Reasons and measurements: comments in `experiments.toml`, `reports/REPRODUCTION.md`.\n")
    print("| domain | algorithm | settings |")
    print("|---|---|---|")
    for d in DOMAINS:
        for algo, fields in algo_fields().items():
            s = exp.algo_settings(d, algo, "paper")
            changed = [f for f in fields if getattr(s, f) != getattr(base[algo], f)]
            if changed:
                text = ", ".join(f"`{f}` = {getattr(s, f)}" for f in changed)
                print(f"| {d} | {algo} | {text} |")
    print(READINGS)
    print_bounds()


def print_own_training(exp, rows: dict[str, dict]) -> None:
    """The training settings an algorithm's own tables set away from its domain's column."""
    print("\n## Per-algorithm training settings\n")
    print("An algorithm's tables may override its domain's training settings for it alone")
    print("(docs/USAGE.md, *Experiments file*).", end=" ")
    found = []
    for d in DOMAINS:
        for algo in algo_fields():
            own = dataclasses.asdict(exp.train_settings(d, "paper", algo))
            changed = [k for k, v in own.items() if v != rows[d][k]]
            if changed:
                found.append(f"| {d} | {algo} | " + ", ".join(f"`{k}` = {own[k]}" for k in changed))
    if not found:
        print("In `paper` none does: every algorithm of a domain\ntrains with its column above.")
        return
    print("In `paper`:\n\n| domain | algorithm | settings |\n|---|---|---|")
    print("\n".join(f"{row} |" for row in found))


def print_bounds() -> None:
    """Every setting's declared bound (safecli.core.bounds), the one every check reads."""
    print("\n## What each setting may hold\n")
    print("Declared once per field (`safecli/config/settings.py`, `safecli/algorithms.py`);")
    print("experiments.toml, `--set`,")
    print("`sweep --param` and the Python API are all checked against it. Every number must")
    print("be finite. A list's bound applies to each of its items. An algorithm knob belongs")
    print("to one block of `safecli/algorithms.py`; only the blocks an algorithm reads enter")
    print("its configuration hash.\n")
    print("| setting | read by | bound | list length |")
    print("|---|---|---|---|")
    owner = {f.name: "every learner (training settings)" for f in dataclasses.fields(TrainSettings)}
    for block in KNOB_BLOCKS:
        readers = [a.name for a in ALGORITHMS.values() if block in a.blocks]
        for f in dataclasses.fields(block):
            owner[f.name] = f"`{block.__name__}`: " + ", ".join(readers)
    for cls in (TrainSettings, AlgoSettings):
        hints = typing.get_type_hints(cls)
        for name, b in bounds(cls).items():
            each = b.items.text() if b.items else b.text()
            if hints[name] is bool:
                each = "true or false"
            elif typing.get_origin(hints[name]) is dict:
                each = "a table of the domain simulator's parameters"
            elif type(None) in typing.get_args(hints[name]):
                each += " (or unset)"
            length = ""
            if b.items:
                length = f"{b.min_items} to {b.max_items}" if b.max_items else f">= {b.min_items}"
            print(f"| `{name}` | {owner[name]} | {each} | {length} |")


if __name__ == "__main__":
    main()
