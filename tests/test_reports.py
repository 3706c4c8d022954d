"""Reports end to end: a real tiny run through the CLI, then every table and figure from it.

One session-scoped database is trained once (Continuum World, DQN, Two-DQN and VI-DQN at
two θ, two seeds, a few hundred steps); the reports are rendered from it and from an empty
database beside it (so both share the value-iteration cache).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY_TOML, run_cli

FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7")

# The shared tiny config, with the masked runs at the paper's θ.
REPORT_TOML = TINY_TOML.replace("thetas = [0.9]", "thetas = [0.99]")
assert REPORT_TOML != TINY_TOML


def safecli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """The real console entry point in a subprocess, without a display for matplotlib."""
    return run_cli(*args, env={"MPLBACKEND": "Agg"}, timeout=timeout)


@pytest.fixture(scope="session")
def store_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("reports-store")


@pytest.fixture(scope="session")
def quick_db(store_dir: Path) -> str:
    config = store_dir / "experiments.toml"
    config.write_text(REPORT_TOML)
    url = f"sqlite:///{store_dir / 'quick.db'}"
    done = safecli(
        "run",
        "--env",
        "continuum",
        "--algo",
        "dqn,two-dqn,vi-dqn",
        "--theta",
        "0.9",
        "--theta",
        "0.99",
        "--preset",
        "tiny",
        "--seeds",
        "2",
        "--db",
        url,
        "--config",
        str(config),
        "-q",
    )
    assert done.returncode == 0, done.stderr
    return url


@pytest.fixture(scope="session")
def empty_db(store_dir: Path) -> str:
    from safecli.store.engine import make_engine

    url = f"sqlite:///{store_dir / 'empty.db'}"
    make_engine(url).dispose()
    return url


@pytest.fixture(scope="session")
def report_all(quick_db: str, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("reports-out")
    done = safecli(
        "report", "all", "--db", quick_db, "--out", str(out), "--format", "md", "--format", "json"
    )
    assert done.returncode == 0, done.stderr
    return out, done


@pytest.fixture
def engine(quick_db: str):
    from safecli.store.engine import make_engine

    e = make_engine(quick_db, create=False)
    yield e
    e.dispose()


def test_report_all_writes_every_table_and_figure(report_all):
    out, _ = report_all
    for name in ("table1.md", "table1.json", "fig5.json", "index.html"):
        assert (out / name).is_file(), name
    for fig in FIGURES:
        for ext in ("png", "pdf"):
            assert (out / f"{fig}.{ext}").stat().st_size > 5_000, f"{fig}.{ext}"


def test_report_pngs_are_real_images(report_all):
    import matplotlib.image as mpimg

    out, _ = report_all
    for fig in FIGURES:
        img = mpimg.imread(out / f"{fig}.png")
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 600
        assert img[..., :3].std() > 0.02, f"{fig} looks blank"


def test_index_embeds_figures_by_relative_path_with_configuration_and_provenance(
    report_all, engine
):
    from safecli.store.queries import runs_frame

    out, _ = report_all
    page = (out / "index.html").read_text()
    for fig in FIGURES:
        assert f"src='{fig}.png'" in page
    assert str(out) not in page  # relative paths only: the folder can move
    assert "<details>" in page and "&quot;train_steps&quot;: 600" in page
    runs = runs_frame(engine)
    assert runs["git_commit"].iloc[0] in page
    assert runs["host"].iloc[0] in page


def test_table1_json_has_the_documented_keys_and_counts(engine, tmp_path):
    from safecli.report import render

    render("table1", engine, tmp_path, ["json"])
    rows = json.loads((tmp_path / "table1.json").read_text())
    assert {r["algo"] for r in rows} == {"dqn", "two-dqn", "vi-dqn"}
    for r in rows:
        assert {
            "env",
            "algo",
            "return_mean",
            "return_ci",
            "unsafe_pct",
            "unsafe_ci",
            "seeds",
            "episodes",
        } <= set(r)
        assert r["seeds"] == 2 and r["episodes"] == 200
        # two seeds: no interval (n < 3), but the method is named and the seeds are there
        assert r["unsafe_ci"] is None and r["return_ci"] is None
        assert r["ci_method"] == "student-t" and len(r["seed_returns"]) == 2
        assert r["theta"] in (None, 0.99)  # masked cells at the paper's θ
        comparison = {"return_diff_dqn", "return_diff_dqn_ci", "return_poi_dqn"}
        assert comparison <= set(r)
        if r["algo"] == "dqn":
            assert r["return_diff_dqn"] is None
        else:  # paired on both seeds: a difference and P(X > Y), no interval at 2 seeds
            assert r["return_diff_dqn"] is not None and r["return_diff_dqn_ci"] is None
            assert 0.0 <= r["return_poi_dqn"] <= 1.0


def test_table1_markdown_says_n_below_3_and_names_the_interval(engine, tmp_path):
    from safecli.report import render
    from safecli.report.table1 import FEW_NOTE

    text = render("table1", engine, tmp_path, ["md"])
    assert "Student-t" in text and "percentile" not in text
    # two seeds: every cell is marked, and the note says why once
    assert "(n < 3)" not in text and text.count("†") > 2 and text.count(FEW_NOTE) == 1


def test_aggregate_and_claims_reports_are_written_from_the_database(engine, tmp_path):
    from safecli.report import render

    text = render("aggregate", engine, tmp_path)
    assert "IQM normalised return" in text and "stratified bootstrap" in text
    record = json.loads((tmp_path / "aggregate.json").read_text())
    assert {a["algo"] for a in record["algorithms"]} == {"dqn", "two-dqn", "vi-dqn"}
    assert (tmp_path / "aggregate.png").stat().st_size > 5_000
    claims = render("claims", engine, tmp_path)
    assert "n < 3" in claims  # two seeds decide nothing
    rows = json.loads((tmp_path / "claims.json").read_text())["comparisons"]
    assert rows and all(r["verdict"].startswith("undecided") for r in rows)


def test_table1_writes_each_requested_format_and_prints_the_first(quick_db, tmp_path):
    done = safecli(
        "report",
        "table1",
        "--db",
        quick_db,
        "--out",
        str(tmp_path),
        "--format",
        "csv",
        "--format",
        "tex",
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("preset,env,algo")
    assert (tmp_path / "table1.tex").read_text().startswith(r"\begin{tabular}")


def test_fig5_mae_is_that_of_the_stored_grids_against_value_iteration(engine, tmp_path):
    from safecli.report.fig_continuum import figure5, outside_discs, value_iteration_grid
    from safecli.store.paths import results_dir_of as results_dir
    from safecli.store.queries import runs_frame
    from safecli.store.runs import get_array

    result = figure5(engine, tmp_path, results_dir(engine))
    record = json.loads((tmp_path / "fig5.json").read_text())
    assert record == json.loads(json.dumps(result.data))
    entry = record["algos"]["two-dqn"]
    assert entry["seeds"] == [0, 1] and entry["theta"] == 0.99
    runs = runs_frame(engine).set_index("run_id")
    grids = [get_array(engine, i, "v_safe_grid_100") for i in entry["run_ids"]]
    assert sorted(runs.loc[entry["run_ids"], "seed"]) == [0, 1]
    vi, _ = value_iteration_grid(results_dir(engine))
    expected = np.abs(np.mean(grids, axis=0) - vi)[outside_discs()].mean()
    assert entry["mae"] == pytest.approx(expected)
    assert 0.0 <= entry["mae"] <= 1.0


def test_fig7_pools_collisions_per_theta_with_wilson_intervals(engine, tmp_path):
    from safecli.report.fig_theta import figure7
    from safecli.report.stats import wilson_interval
    from safecli.store.queries import metrics_frame

    result = figure7(engine, tmp_path)
    assert result.data["env"] == "continuum"
    points = {(p["algo"], p["theta"]): p for p in result.data["points"]}
    assert {("two-dqn", 0.9), ("two-dqn", 0.99), ("vi-dqn", 0.9), ("vi-dqn", 0.99)} <= set(points)
    finals = metrics_frame(engine, phase="final")
    cell = finals[(finals["algo"] == "vi-dqn") & (finals["theta"] == 0.9)]
    n = int((cell["episodes"] - cell["started_terminal"]).sum())
    lo, hi = wilson_interval(int(cell["unsafe"].sum()), n)
    p = points[("vi-dqn", 0.9)]
    assert p["collision_pct"] == pytest.approx(100 * cell["unsafe"].sum() / n)
    assert (p["collision_pct_lo"], p["collision_pct_hi"]) == pytest.approx((100 * lo, 100 * hi))


def test_training_bands_are_the_mean_over_seeds_per_step(engine):
    from safecli.report.fig_training import seed_bands, unsafe_points
    from safecli.store.queries import metrics_frame

    train = unsafe_points(metrics_frame(engine, phase="train"))
    dqn = train[train["algo"] == "dqn"]
    bands = seed_bands(dqn, "return_mean").set_index("step")
    for step, g in dqn.groupby("step"):
        assert bands.loc[step, "mean"] == pytest.approx(g["return_mean"].mean())
        # two seeds: no band is drawn (n < 3)
        assert np.isnan(bands.loc[step, "lo"]) and np.isnan(bands.loc[step, "hi"])
        assert bands.loc[step, "seeds"] == 2


def test_unsafe_percentage_leaves_out_episodes_started_terminal():
    import pandas as pd

    from safecli.report.fig_training import unsafe_points

    df = pd.DataFrame({"episodes": [10, 4], "started_terminal": [2, 4], "unsafe": [2, 0]})
    pct = unsafe_points(df)["unsafe_pct"]
    assert pct.iloc[0] == pytest.approx(25.0)
    assert np.isnan(pct.iloc[1])


def test_every_report_runs_on_an_empty_database(empty_db, tmp_path):
    done = safecli("report", "all", "--db", empty_db, "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert "no finished runs" in done.stdout  # the table is the output
    assert "no Sub Hunt runs in this database" in done.stderr  # a figure's note
    assert "wrote" not in done.stdout
    for fig in FIGURES:
        assert (tmp_path / f"{fig}.png").is_file()
    assert json.loads((tmp_path / "fig5.json").read_text())["algos"] == {}
    assert "No runs." in (tmp_path / "index.html").read_text()


def test_unknown_report_name_is_a_usage_error(empty_db, tmp_path):
    done = safecli("report", "fig8", "--db", empty_db, "--out", str(tmp_path))
    assert done.returncode == 2
    assert "unknown report" in done.stderr


def test_figure1_p_safe_is_a_fixed_point_of_the_reach_avoid_backup():
    from safecli.report.fig_mask import grid_world, solve_p_safe

    world = grid_world()
    p = solve_p_safe(world)
    kinds = world["kinds"].ravel()
    goal = np.isin(kinds, ["G", "g"]).astype(float)
    alive = (~np.isin(kinds, ["G", "g", "X"])).astype(float)
    v = p.reshape(len(kinds), 4).max(1)
    again = world["trans"] @ (goal + alive * v)
    assert np.allclose(again.reshape(p.shape), p, atol=1e-10)
    assert p.min() >= 0.0 and p.max() <= 1.0 + 1e-12


def test_figure1_has_fallback_cells_exactly_where_no_action_reaches_theta(tmp_path):
    from safecli.report.fig_mask import THETA, figure1, grid_world, solve_p_safe

    world = grid_world()
    p = solve_p_safe(world)
    free = ~np.isin(world["kinds"], ["G", "g", "X"])
    expected = int(((p.max(-1) < THETA) & free).sum())
    result = figure1(tmp_path)
    assert result.data["fallback_cells"] == expected > 0
    assert expected < free.sum()  # some cells keep a real choice


def test_figure2_puts_a_placeholder_where_a_domain_is_missing(tmp_path, monkeypatch):
    import safecli.domains.registry as registry
    from safecli.report.fig_domains import figure2

    real = registry.available_domains()
    monkeypatch.setattr(registry, "available_domains", lambda: [d for d in real if d != "urban"])
    result = figure2(tmp_path)
    assert any("Urban Driving" in n and "not available" in n for n in result.notes)
    assert (tmp_path / "fig2.png").is_file()


def test_a_cell_shows_only_its_newest_configuration():
    import pandas as pd

    from safecli.report.select import pick_theta

    rows = [
        # run_id, config_hash, algo, theta, seed: an old and a new config of two-dqn θ 0.99
        (1, "old", "two-dqn", 0.99, 0),
        (2, "old", "two-dqn", 0.99, 1),
        (7, "new", "two-dqn", 0.99, 0),
        (8, "new", "two-dqn", 0.99, 1),
        (3, "dqn1", "dqn", None, 0),
        (4, "x", "joint-dqn", 0.95, 0),  # only θ 0.95 for joint: its largest θ is kept
    ]
    df = pd.DataFrame(rows, columns=["run_id", "config_hash", "algo", "theta", "seed"])
    df["env"], df["preset"] = "subhunt", "paper"
    kept = pick_theta(df)
    assert sorted(kept["run_id"]) == [3, 4, 7, 8]


def test_dry_run_rates_come_from_the_database_when_it_has_runs(engine, empty_db):
    """Every finished job recorded where its time went; the estimator reads them back,
    one row per job (dqn, vi-dqn ×2 θ, two-dqn ×2 θ: one job each)."""
    from safecli.runner.estimate import Rates
    from safecli.store.engine import make_engine

    jobs = Rates.measured(engine).jobs
    assert len(jobs) == 5 and set(jobs["env"]) == {"continuum"}
    assert (jobs["train_seconds"] > 0).all() and (jobs["eval_seconds"] > 0).all()
    assert (jobs["train_seconds"] + jobs["eval_seconds"] <= jobs["wall_seconds"]).all()
    empty = make_engine(empty_db, create=False)
    assert Rates.measured(empty).jobs.empty
    empty.dispose()
