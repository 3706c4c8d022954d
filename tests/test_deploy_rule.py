"""A preset's ``deploy_rule``: a second final evaluation of the last iterate under another
mask rule (phase ``final_rule``, the same episodes as ``final``), which training never reads.

Checked here: under the run's own rule and θ it reproduces ``final`` exactly (so the kept
policy it evaluates is the trained one); the risk budget writes its own row without
touching ``final``; Table 1's ``rule`` deployment mixes it with DQN's plain finals; the
knobs leave Two-DQN's shared stage 1 alone; bad values are configuration errors."""

import dataclasses

import pandas as pd
import pytest

from safecli.config import ConfigError, expand_runs, load_experiments
from safecli.report.table1 import table1_frame
from safecli.runner.job import Job, run_job
from safecli.runner.stage1 import stage1_key
from safecli.store.engine import make_engine
from safecli.store.schema import FINAL_BEST_RULE, FINAL_RULE


def _spec(tiny_config, algo, **algo_changes):
    exp = load_experiments(tiny_config)
    (spec,) = expand_runs(exp, ["continuum"], [algo], "tiny")
    if algo_changes:
        algo_settings = dataclasses.replace(spec.algo_settings, **algo_changes)
        spec = dataclasses.replace(spec, algo_settings=algo_settings)
    return spec


def _finals(db):
    engine = make_engine(db)
    df = pd.read_sql(
        "select run_id, phase, step, episodes, return_mean, unsafe, goal, timeout,"
        " mask_fallback_rate from metrics",
        engine,
    )
    engine.dispose()
    return df[df["phase"].str.startswith("final")].sort_values(["run_id", "phase"])


def test_rule_row_beside_an_unchanged_final(tiny_config, tmp_path):
    plain = _spec(tiny_config, "joint-dqn")
    same = _spec(tiny_config, "joint-dqn", deploy_rule="absolute")  # the run's own rule and θ
    budget = _spec(tiny_config, "joint-dqn", deploy_rule="budget", deploy_theta=0.5)
    assert len({plain.config_hash, same.config_hash, budget.config_hash}) == 3
    out = {}
    for name, spec in (("plain", plain), ("same", same), ("budget", budget)):
        db = f"sqlite:///{tmp_path}/{name}.db"
        assert run_job(Job(spec, (0,), db, str(tmp_path / name))).error is None
        out[name] = _finals(db)
    assert set(out["plain"]["phase"]) == {"final"}
    cols = ["step", "episodes", "return_mean", "unsafe", "goal", "timeout", "mask_fallback_rate"]
    for name in ("same", "budget"):  # training never reads the knobs: "final" is unchanged
        final = out[name][out[name]["phase"] == "final"]
        pd.testing.assert_frame_equal(
            out["plain"][cols].reset_index(drop=True), final[cols].reset_index(drop=True)
        )
    same = out["same"].set_index("phase")
    assert same.loc[FINAL_RULE, cols].tolist() == same.loc["final", cols].tolist()
    rule = out["budget"].set_index("phase").loc[FINAL_RULE]
    assert rule["episodes"] == out["plain"]["episodes"].iloc[0]
    assert 0.0 <= rule["mask_fallback_rate"] <= 1.0


def test_table1_rule_deployment_keeps_dqn_as_its_baseline(tiny_config, tmp_path):
    db = f"sqlite:///{tmp_path}/r.db"
    for spec in (
        _spec(tiny_config, "dqn"),
        _spec(tiny_config, "joint-dqn", deploy_rule="budget", deploy_theta=0.5),
    ):
        assert run_job(Job(spec, (0, 1), db, str(tmp_path / "r"))).error is None
    engine = make_engine(db)
    last, rule = table1_frame(engine, "last"), table1_frame(engine, "rule")
    engine.dispose()
    by = {d: t.set_index("algo") for d, t in (("last", last), ("rule", rule))}
    assert by["rule"].loc["dqn", "return_mean"] == by["last"].loc["dqn", "return_mean"]
    assert by["rule"].loc["joint-dqn", "seeds"] == 2
    finals = _finals(db)
    budget = finals[finals["phase"] == FINAL_RULE]["return_mean"].mean()
    assert by["rule"].loc["joint-dqn", "return_mean"] == pytest.approx(budget)


def test_knobs_leave_stage1_shared_and_are_validated(tiny_config):
    plain = _spec(tiny_config, "two-dqn")
    ruled = _spec(tiny_config, "two-dqn", deploy_rule="budget", deploy_theta=0.998)
    assert plain.config_hash != ruled.config_hash
    assert stage1_key(plain, [0, 1]) == stage1_key(ruled, [0, 1])
    for bad in ({"deploy_rule": "sometimes"}, {"deploy_theta": 1.5}):
        settings = dataclasses.replace(plain.algo_settings, **bad)
        with pytest.raises(ConfigError, match="deploy_"):
            settings.validate("algos.two-dqn")


def test_best_checkpoint_under_the_rule(tiny_config, tmp_path):
    """With deploy_best and a deploy_rule, the best checkpoint is also evaluated under the
    rule (phase final_best_rule, at the best step); under the run's own rule and θ it is
    the final_best row exactly; Table 1's best-rule shows DQN at its best checkpoint."""

    def with_best(spec):
        return dataclasses.replace(spec, train=dataclasses.replace(spec.train, deploy_best=True))

    db = f"sqlite:///{tmp_path}/b.db"
    specs = {
        "dqn": with_best(_spec(tiny_config, "dqn")),
        "same": with_best(_spec(tiny_config, "joint-dqn", deploy_rule="absolute")),
        "budget": with_best(
            _spec(tiny_config, "joint-dqn", deploy_rule="budget", deploy_theta=0.5)
        ),
    }
    for spec in specs.values():
        assert run_job(Job(spec, (0, 1), db, str(tmp_path / "b"))).error is None
    finals = _finals(db)
    engine = make_engine(db)
    runs = pd.read_sql("select id, config_hash from runs", engine).set_index("id")["config_hash"]
    finals["cell"] = finals["run_id"].map(
        lambda i: next(n for n, s in specs.items() if s.config_hash == runs[i])
    )
    cols = ["step", "episodes", "return_mean", "unsafe", "goal", "timeout", "mask_fallback_rate"]
    dqn = finals[finals["cell"] == "dqn"]
    assert FINAL_BEST_RULE not in set(dqn["phase"])  # no rule, no row
    for cell in ("same", "budget"):
        rows = finals[finals["cell"] == cell].set_index(["run_id", "phase"])
        for run_id in rows.index.get_level_values(0).unique():
            best, ruled = rows.loc[(run_id, "final_best")], rows.loc[(run_id, FINAL_BEST_RULE)]
            assert ruled["step"] == best["step"] and ruled["episodes"] == best["episodes"]
            if cell == "same":
                assert ruled[cols].tolist() == best[cols].tolist()
    tables = {d: table1_frame(engine, d).set_index("algo") for d in ("best", "best-rule")}
    engine.dispose()
    assert tables["best-rule"].loc["dqn", "return_mean"] == tables["best"].loc["dqn", "return_mean"]
    joint = tables["best-rule"].loc["joint-dqn"]
    assert joint["seeds"] == 2 and joint["phases"] == [FINAL_BEST_RULE]
    shown = finals[finals["run_id"].isin(joint["run_ids"]) & (finals["phase"] == FINAL_BEST_RULE)]
    assert joint["return_mean"] == pytest.approx(shown["return_mean"].mean())
