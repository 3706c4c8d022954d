"""Hyperparameter search on design seeds, the same for every method (docs/TUNING.md).

`space` (search spaces from TOML), `seeds` (the design seeds), `study` (Optuna's storage and
its deterministic sampler), `objective` (a trial's score from the store), `search` (the
loop: each trial an ordinary run through the runner), `fragment` (the best trial as an
experiments.toml fragment). Optuna is an optional dependency (``pip install safecli[tune]``).
"""
