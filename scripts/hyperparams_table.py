"""Print the paper preset's per-domain hyperparameters as a Markdown table (for the docs).

python scripts/hyperparams_table.py > docs/HYPERPARAMETERS.md
"""

from __future__ import annotations

import dataclasses
import typing

from safecli.algorithms import ALGORITHMS, KNOB_BLOCKS, algo_fields
from safecli.bounds import bounds
from safecli.config import AlgoSettings, TrainSettings, default_config_path, load_experiments

DOMAINS = ["subhunt", "continuum", "navigation", "urban"]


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
    print_bounds()


def print_bounds() -> None:
    """Every setting's declared bound (safecli.bounds), the one every check reads."""
    print("\n## What each setting may hold\n")
    print("Declared once per field (`safecli/config.py`, `safecli/algorithms.py`);")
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
