"""Figure 6: the schedules come from the stored configuration, with the trainers' rules."""

from __future__ import annotations

import numpy as np

from safecli.config import load_experiments
from safecli.report.fig_schedules import figure6, schedules
from safecli.store.engine import make_engine


def _cfg(tiny_config, algo):
    from safecli.config import expand_runs

    spec = expand_runs(load_experiments(tiny_config), ["continuum"], [algo], "tiny")[0]
    return spec.identity()


def test_two_dqn_schedule_has_its_stage_boundary(tiny_config):
    cfg = _cfg(tiny_config, "two-dqn")  # stage1_steps = 400, train_steps = 600
    s = schedules("two-dqn", cfg, 0.95)
    assert s["boundary"] == 400 and s["steps"][-1] == 1000
    assert s["eps"][0] == 1.0 and np.isclose(s["eps"][-1], cfg["train"]["eps_end"])
    g = s["gamma_safe"][s["steps"] <= 400]
    assert np.isclose(g[0], 0.95) and np.isclose(g[-1], 1.0, atol=1e-3) and np.all(np.diff(g) >= 0)
    assert np.isnan(s["gamma_safe"][s["steps"] > 400]).all()  # no P_safe learning in stage 2


def test_joint_dqn_beta_decays_to_zero(tiny_config):
    s = schedules("joint-dqn", _cfg(tiny_config, "joint-dqn"), 0.95)
    assert s["beta"][0] == 1.0 and s["beta"][-1] == 0.0 and s["boundary"] is None


def test_empty_database_still_writes_the_figure(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'empty.db'}")
    result = figure6(engine, tmp_path)
    assert all(f.exists() for f in result.files) and result.notes
