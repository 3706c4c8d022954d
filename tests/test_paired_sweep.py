"""`safecli report paired`: a swept knob's values against its baseline, paired by seed, and
only the runs that differ from the baseline in that knob alone."""

from __future__ import annotations

import json
import subprocess

from tests.conftest import TINY_TOML, run_cli


def test_a_sweep_paired_against_its_baseline_value(tmp_path):
    cfg = tmp_path / "experiments.toml"
    cfg.write_text(TINY_TOML.replace("train_steps = 600", "train_steps = 300"))
    db = f"sqlite:///{tmp_path / 'r.db'}"
    env = {"SAFECLI_RESULTS": str(tmp_path / "res")}
    common = ["--algos", "dqn", "--seeds", "3", "--preset", "tiny", "--config", str(cfg)]
    for param, values in (("lr", "0.001,0.0005"), ("target_update", "100,50")):
        out = run_cli("sweep", "continuum", "--param", param, "--values", values, *common,
                      "--db", db, "-q", env=env)  # fmt: skip
        assert out.returncode == 0, out.stderr

    def paired(*extra: str) -> subprocess.CompletedProcess:
        return run_cli("report", "paired", "--db", db, "--env", "continuum", *extra, env=env)

    def target_update_values(stdout: str) -> list[str]:
        return sorted(
            line.split(" | ")[0] for line in stdout.splitlines() if line[:3] in ("| 1", "| 5")
        )

    res = paired("--param", "lr", "--baseline", "0.001")
    assert res.returncode == 0, res.stderr
    rows = [line for line in res.stdout.splitlines() if line.startswith("| 0.")]
    assert [r.split(" | ")[1] for r in rows] == ["0,1,2", "0,1,2"]  # both values, 3 seeds
    base, other = rows if rows[0].startswith("| 0.001 ") else rows[::-1]
    assert base.count("—") == 4 and "[" in other.split(" | ")[6]  # Δ with a 95 % interval
    # target_update = 50 differs from the baseline in another knob: not one of lr's values
    assert len(rows) == 2
    # --json: the same numbers as data, the table's Δ column included
    res = paired("--param", "lr", "--baseline", "0.001", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["report"] == "paired" and data["param"] == "lr" and "Student-t" in data["interval"]
    by_value = {r["value"]: r for r in data["rows"]}
    assert set(by_value) == {"0.001", "0.0005"} and by_value["0.001"]["vs_baseline"] is None
    delta = by_value["0.0005"]["vs_baseline"]["unsafe_pp"]
    assert delta["seeds"] == 3 and f"{delta['mean']:+.3g}" in other.split(" | ")[6]
    res = paired("--param", "target_update", "--baseline", "100")  # lr = 0.0005 is not a value
    assert target_update_values(res.stdout) == ["| 100", "| 50"], res.stdout
    res = paired("--param", "gamma", "--baseline", "0.99")
    assert res.returncode != 0 and "no finished sweep of gamma" in res.stderr
    res = paired("--param", "lr", "--baseline", "0.001", "--deploy", "rule")
    assert res.returncode != 0 and "with phase final_rule" in res.stderr  # DQN has no rule
    # --where picks the sweep: lr's runs with target_update = 50 hold one lr value only
    res = paired("--param", "lr", "--baseline", "0.0005", "--where", "target_update=50")
    assert res.returncode != 0 and "no finished sweep of lr" in res.stderr
    res = paired("--param", "target_update", "--baseline", "100", "--where", "lr=0.001")
    assert res.returncode == 0 and target_update_values(res.stdout) == ["| 100", "| 50"], res.stdout
    # A second sweep of target_update from lr = 0.0005: as many values as the first, so the
    # script refuses to guess and names the knob that tells them apart
    slow = tmp_path / "slow.toml"
    slow.write_text(cfg.read_text().replace("[defaults]", "[defaults]\nlr = 0.0005"))
    out = run_cli("sweep", "continuum", "--param", "target_update", "--values", "100,50",
                  *common[:-2], "--config", str(slow), "--db", db, "-q", env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    res = paired("--param", "target_update", "--baseline", "100")
    assert res.returncode != 0 and "--where" in res.stderr and "lr" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = paired("--param", "target_update", "--baseline", "100", "--where", "lr=0.0005")
    assert res.returncode == 0 and target_update_values(res.stdout) == ["| 100", "| 50"], res.stdout


def test_presets_paired_against_a_baseline_preset(tmp_path):
    """``--param preset`` pairs whole configurations, named by their preset, by seed."""
    cfg = tmp_path / "experiments.toml"
    text = TINY_TOML.replace("train_steps = 600", "train_steps = 300")
    cfg.write_text(text + "[presets.slow.defaults]\nlr = 0.0005\n")
    db = f"sqlite:///{tmp_path / 'r.db'}"
    env = {"SAFECLI_RESULTS": str(tmp_path / "res")}
    for preset in ("tiny", "slow"):
        out = run_cli("run", "--env", "continuum", "--algo", "dqn", "--seeds", "2", "--preset",
                      preset, "--config", str(cfg), "--db", db, "-q", env=env)  # fmt: skip
        assert out.returncode == 0, out.stderr
    res = run_cli("report", "paired", "--db", db, "--env", "continuum", "--param", "preset",
                  "--baseline", "tiny", env=env)  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = {line.split(" | ")[0]: line for line in res.stdout.splitlines() if line[:3] == "| s"}
    rows |= {line.split(" | ")[0]: line for line in res.stdout.splitlines() if line[:3] == "| t"}
    assert set(rows) == {"| slow", "| tiny"}, res.stdout
    assert rows["| tiny"].count("—") == 4 and rows["| slow"].split(" | ")[1] == "0,1"


def test_a_training_setting_left_out_of_the_identity_at_its_default_still_pairs(tmp_path):
    """q_loss entered the settings after the first hashes: a run at its default ("huber")
    stores no q_loss at all, and DQN stores no algorithm settings either. The sweep's
    baseline runs are still found, as the default's value."""
    cfg = tmp_path / "experiments.toml"
    cfg.write_text(TINY_TOML.replace("train_steps = 600", "train_steps = 300"))
    db = f"sqlite:///{tmp_path / 'r.db'}"
    env = {"SAFECLI_RESULTS": str(tmp_path / "res")}
    out = run_cli("sweep", "continuum", "--param", "q_loss", "--values", "huber,mse",
                  "--algos", "dqn", "--seeds", "3", "--preset", "tiny", "--config", str(cfg),
                  "--db", db, "-q", env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    res = run_cli("report", "paired", "--db", db, "--env", "continuum", "--param", "q_loss",
                  "--baseline", "huber", "--json", env=env)  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = {r["value"]: r for r in json.loads(res.stdout)["rows"]}
    assert set(rows) == {"huber", "mse"} and rows["mse"]["vs_baseline"]["unsafe_pp"]["seeds"] == 3
