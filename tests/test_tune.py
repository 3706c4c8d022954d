"""`safecli tune`: reproducible proposals, resume without re-training, trials that are
ordinary runs, design seeds only, one-line errors for a bad space."""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("optuna")

from safecli.config import ConfigError, expand_runs, load_experiments  # noqa: E402
from safecli.tune import search  # noqa: E402
from safecli.tune.fragment import fragment  # noqa: E402
from safecli.tune.search import TuneRequest, run_tune  # noqa: E402
from safecli.tune.seeds import design_seeds  # noqa: E402
from safecli.tune.space import load_space  # noqa: E402
from safecli.validation import BadInput  # noqa: E402

TOML = """
[defaults]
hidden = [16, 16]
train_steps = 300
learning_starts = 100
checkpoint_every = 100
buffer_size = 1000
target_update = 100
eval_episodes = 5
final_episodes = 50
seeds = 1
thetas = [0.9]

[presets.tiny]
"""

SPACE = """
[tune.space.small]
lr = { low = 1e-4, high = 3e-3, log = true }
double_q = [false, true]
n_step = [1, 3]
"""


def _files(folder: Path) -> tuple[Path, Path]:
    config, spaces = folder / "experiments.toml", folder / "spaces.toml"
    config.write_text(TOML)
    spaces.write_text(SPACE)
    return config, spaces


def _tune(folder: Path, trials: int = 2, study: str | None = None):
    config, spaces = _files(folder)
    req = TuneRequest(
        env="continuum",
        algo="dqn",
        space=load_space("small", spaces),
        trials=trials,
        seeds=[0],
        preset="tiny",
    )
    db = f"sqlite:///{folder / 'store.db'}"
    return run_tune(
        req,
        load_experiments(config),
        db_url=db,
        results_dir=folder / "store.results",
        study_db=study,
        quiet=True,
        say=lambda _line: None,
    )


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tuned")
    return folder, _tune(folder)


def test_trials_train_ordinary_runs_on_the_design_seeds(tuned):
    _folder, result = tuned
    assert [t.slot for t in result.trials] == [0, 1]
    assert all(t.trained_seeds == [0] for t in result.trials)
    assert len({t.config_hash for t in result.trials}) == 2


def test_same_command_again_trains_nothing(tuned, monkeypatch):
    folder, first = tuned

    def no_training(*_args):
        raise AssertionError("a finished trial was trained again")

    monkeypatch.setattr(search, "_train_and_score", no_training)
    again = _tune(folder)
    assert [t.params for t in again.trials] == [t.params for t in first.trials]
    assert not again.failed


def test_a_fresh_study_proposes_the_same_trials_and_reuses_their_runs(tuned, tmp_path):
    """The study's file gone, the same command proposes the same settings, and the store's
    finished runs of those configurations are reused, not trained again."""
    folder, first = tuned
    fresh = _tune(folder, study=f"sqlite:///{tmp_path / 'other-optuna.db'}")
    assert [t.params for t in fresh.trials] == [t.params for t in first.trials]
    assert [t.config_hash for t in fresh.trials] == [t.config_hash for t in first.trials]
    assert all(t.trained_seeds == [] for t in fresh.trials)


def test_more_trials_continue_the_study(tuned, tmp_path):
    folder, first = tuned
    study = f"sqlite:///{tmp_path / 'continued.db'}"
    _tune(folder, trials=2, study=study)
    more = _tune(folder, trials=3, study=study)
    assert [t.params for t in more.trials[:2]] == [t.params for t in first.trials]
    assert more.trials[2].trained_seeds == [0]  # only the new trial trains


def test_an_interrupted_trial_is_proposed_again_with_its_settings(tuned, tmp_path, monkeypatch):
    folder, first = tuned
    study = f"sqlite:///{tmp_path / 'cut.db'}"
    real = search._train_and_score
    calls = []

    def cut_at_second(batch, *args):
        calls.append(batch[0][0])
        if batch[0][0] == 1:
            raise KeyboardInterrupt
        return real(batch, *args)

    monkeypatch.setattr(search, "_train_and_score", cut_at_second)
    with pytest.raises(KeyboardInterrupt):
        _tune(folder, study=study)
    monkeypatch.setattr(search, "_train_and_score", real)
    resumed = _tune(folder, study=study)
    assert calls == [0, 1]
    assert [t.params for t in resumed.trials] == [t.params for t in first.trials]


def test_the_fragment_pastes_into_experiments_toml_as_the_best_trial(tuned):
    folder, result = tuned
    text = fragment(result)
    assert text.startswith("# 2 trials on design seeds 0, objective safe-return")
    config = folder / "pasted.toml"
    config.write_text(TOML + "\n" + text)
    (spec,) = expand_runs(load_experiments(config), ["continuum"], ["dqn"], "tiny")
    assert spec.config_hash == result.best.config_hash  # design_seeds enters no hash
    assert list(spec.design_seeds) == [0]  # the seeds the search chose on, recorded


def test_the_fragment_changes_the_tuned_algorithms_cells_only(tuned):
    """Training settings go into the algorithm's own table: pasting DQN's best trial leaves
    every other method of the domain at its settings and its hash."""
    folder, result = tuned
    pasted = tomllib.loads(fragment(result))["presets"]["tiny"]["domains"]["continuum"]
    assert set(pasted) == {"algos"} and pasted["algos"]["dqn"].pop("design_seeds") == [0]
    assert pasted["algos"]["dqn"] == result.best.params
    others = ["two-dqn", "joint-dqn", "penalty-dqn", "deploy-shield"]
    config = folder / "pasted-others.toml"
    config.write_text(TOML + "\n" + fragment(result))
    before = expand_runs(
        load_experiments(folder / "experiments.toml"), ["continuum"], others, "tiny"
    )
    after = expand_runs(load_experiments(config), ["continuum"], others, "tiny")
    assert [s.config_hash for s in after] == [s.config_hash for s in before]


def test_a_two_dqn_fragment_says_which_methods_read_it_too(tmp_path):
    from safecli.tune.objective import Score
    from safecli.tune.search import TrialResult, TuneResult

    req = TuneRequest("continuum", "two-dqn", load_space("masked"), 1, [0], "tiny")
    score = Score(mean_return=1.0, mean_unsafe=0.0, seed_returns={}, seed_unsafe={}, phase="final")
    best = TrialResult(0, {"lr": 5e-4, "mask_bellman": True}, "h", score, [0])
    text = fragment(TuneResult(req, "study", "url", "base", {}, [best]))
    assert "# also read by deploy-shield, ppo-learned-shield" in text
    config = tmp_path / "e.toml"
    config.write_text(TOML + "\n" + text)
    exp = load_experiments(config)
    dqn, two, shield = expand_runs(exp, ["continuum"], ["dqn", "two-dqn", "deploy-shield"], "tiny")
    assert two.train.lr == shield.train.lr == 5e-4 and dqn.train.lr == 1e-3
    assert two.algo_settings.mask_bellman


def test_trials_start_from_the_algorithms_own_training_settings(tmp_path):
    """A cell whose preset gives DQN its own recipe: the trials start from it, and the
    knob's value before the search is DQN's, not the domain's."""
    config, spaces = _files(tmp_path)
    config.write_text(TOML + "[presets.tiny.algos.dqn]\nlr = 2e-4\nn_step = 3\n")
    req = TuneRequest("continuum", "dqn", load_space("small", spaces), 1, [0], "tiny")
    base = search.base_spec(load_experiments(config), req)
    assert (base.train.lr, base.train.n_step) == (2e-4, 3)
    trial = search.apply(base, {"lr": 1e-3, "double_q": True, "n_step": 1}, "trial 1")
    assert (trial.train.lr, trial.train.double_q, trial.train.n_step) == (1e-3, True, 1)


def test_trials_are_listed_by_safecli_status(tuned, cli):
    folder, result = tuned
    res = cli("status", "--json", "--db", f"sqlite:///{folder / 'store.db'}")
    assert res.returncode == 0, res.stderr
    hashes = {r["config_hash"] for r in json.loads(res.stdout)["runs"]}
    assert {t.config_hash for t in result.trials} <= hashes


def test_the_cli_prints_the_fragment_and_json(tuned, cli):
    folder, result = tuned
    args = ["tune", "continuum", "--algo", "dqn", "--space", "small", "--trials", "2"]
    args += ["--seeds", "0-0", "--preset", "tiny", "--config", str(folder / "experiments.toml")]
    args += ["--space-file", str(folder / "spaces.toml"), "--db", f"sqlite:///{folder}/store.db"]
    res = cli(*args, "-q")
    assert res.returncode == 0, res.stderr
    assert tomllib.loads(res.stdout)["presets"]["tiny"]["domains"]["continuum"]
    out = json.loads(cli(*args, "--json").stdout)
    assert out["best"]["config_hash"] == result.best.config_hash
    assert out["design_seeds"] == [0]


@pytest.mark.parametrize(
    "seeds", ["1000", "995-1004", "0-4,1000", "5"], ids=["one", "range", "list", "count"]
)
def test_confirmation_seeds_and_counts_are_refused(seeds):
    with pytest.raises(BadInput):
        design_seeds(seeds)


def test_confirmation_seeds_exit_2_and_create_nothing(cli, tmp_path):
    db = tmp_path / "x.db"
    res = cli(
        "tune", "continuum", "--algo", "dqn", "--seeds", "998-1002", "--db", f"sqlite:///{db}"
    )
    assert res.returncode == 2
    assert "reserved for confirmation" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not db.exists() and not (tmp_path / "x.results").exists()


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ("lrr = [0.1]", "unknown knob"),
        ("lr = { low = 3e-3, high = 1e-4 }", "must be below"),
        ("lr = { low = 0.0, high = 1e-3, log = true }", "log range"),
        ("n_step = { low = 1.5, high = 4 }", "integer"),
        ("double_q = { low = 0, high = 1 }", "list of choices"),
        ("n_step = [0, 1]", r"n_step must be in \[1, 1000\], got 0"),
        ("safety_loss = ['squared', 'huber']", "safety_loss"),
        ("lr = 0.001", "list of choices or a range"),
        ("seeds = [1, 2]", "not a searchable knob"),
        ("extends = 'nowhere'", "unknown space"),
    ],
)
def test_a_bad_space_is_one_clear_error(tmp_path, table, needle):
    path = tmp_path / "spaces.toml"
    path.write_text(f"[tune.space.bad]\n{table}\n")
    with pytest.raises(ConfigError, match=needle):
        load_space("bad", path)


def test_a_bad_space_exits_2_with_one_line(cli, tmp_path):
    path = tmp_path / "spaces.toml"
    path.write_text("[tune.space.bad]\nlr = { low = 1, high = 0 }\n")
    db = tmp_path / "x.db"
    args = ["--space", "bad", "--space-file", str(path), "--db", f"sqlite:///{db}"]
    res = cli("tune", "continuum", "--algo", "dqn", *args)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "below" in res.stderr
    assert not db.exists()


def test_a_knob_the_method_does_not_read_is_refused(tmp_path):
    config, _ = _files(tmp_path)
    req = TuneRequest("continuum", "dqn", load_space("masked"), 2, [0], "tiny")
    with pytest.raises(ConfigError, match="dqn does not read"):
        run_tune(req, load_experiments(config), db_url="sqlite:///unused", results_dir=tmp_path)


def test_dqn_and_the_masked_methods_search_the_same_shared_switches():
    shared, masked = load_space("shared"), load_space("masked")
    assert {"lr", "reward_scale", "double_q", "dueling", "n_step", "prioritized"} <= set(
        shared.knobs
    )
    assert {k: masked.knobs[k] for k in shared.knobs} == shared.knobs
    for algo in ("dqn", "two-dqn", "joint-dqn", "penalty-dqn", "lagrangian-dqn"):
        shared.check_for(algo)
    for algo in ("two-dqn", "joint-dqn"):
        masked.check_for(algo)


def test_without_optuna_tune_says_how_to_install(monkeypatch):
    from typer.testing import CliRunner

    from safecli.cli import app

    monkeypatch.setitem(sys.modules, "optuna", None)
    res = CliRunner().invoke(app, ["tune", "continuum", "--algo", "dqn"])
    assert res.exit_code == 2
    assert "pip install safecli[tune]" in res.output


def test_a_failed_trial_stops_the_study_and_is_retried_with_its_settings(
    tuned, tmp_path, monkeypatch
):
    from safecli.agents.dqn import DQN

    _folder, first = tuned

    def broken(self, *args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(DQN, "train", broken)
    failed = _tune(tmp_path)
    assert len(failed.failed) == 1 and "trial 1" in failed.failed[0] and "boom" in failed.failed[0]
    assert failed.trials == [] and failed.best is None
    monkeypatch.undo()
    retried = _tune(tmp_path)
    assert not retried.failed
    assert [t.params for t in retried.trials] == [t.params for t in first.trials]


def _propose(storage_url: str, slots: range, space) -> list[dict]:
    """Slots proposed and told a made-up score, as the search loop does, without training."""
    from safecli.tune import study as st

    storage = st.open_storage(storage_url)
    study = st.open_study("s", storage, "maximize", {"test": True})
    out = []
    for slot in slots:
        slot_study = st.reload(study, storage, st.sampler_for(0, slot, False))
        trial = slot_study.ask()
        trial.set_user_attr(st.SLOT, slot)
        params = search.suggest(trial, space)
        slot_study.tell(trial, params["lr"] * (2.0 if params["double_q"] else 1.0))
        out.append(params)
    return out


def test_model_based_proposals_are_the_same_after_a_resume(tmp_path):
    """Past TPE's random start-up trials too, a study continued in a new process proposes
    what one uninterrupted study proposes."""
    space = load_space("shared")
    whole = _propose(f"sqlite:///{tmp_path / 'a.db'}", range(14), space)
    resumed = _propose(f"sqlite:///{tmp_path / 'b.db'}", range(7), space)
    resumed += _propose(f"sqlite:///{tmp_path / 'b.db'}", range(7, 14), space)
    assert resumed == whole
    assert len({json.dumps(p, sort_keys=True) for p in whole}) == 14
