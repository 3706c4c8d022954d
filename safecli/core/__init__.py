"""The ground floor: vocabulary shared by agents, runner and reports, importing none of them.

`masking` (the safe action set and its argmax-P_safe fallback), `schedules` (the linear
schedules of ε, γ_safe and β), `provenance` (what a run records about where it ran),
`metrics` (the metric columns, and `metric_row`, which refuses an unknown key),
`trainer` (the `Trainer` protocol: the runner's contract with the class an algorithm's
row names), `bounds` (every setting's bound, declared once), `numerics` (the numerics
modes), `result_flags` (numbers that must not be read as results).
"""
