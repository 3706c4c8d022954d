"""Bad input, generated: every command line or config with something wrong in it exits 2
with exactly one line on stderr naming the problem, no traceback, and writes nothing.

Hypothesis draws a valid training command (``run`` or ``sweep-theta``, a tiny config, a
SQLite file), then spoils it in one to three ways drawn from every class of bad input
(empty or unknown names, numbers out of range or not finite, option typos, an unreadable
or unusable config file, a config with an impossible or unknown setting, a database URL
that is not one or is in memory). The CLI runs in-process (`CliRunner`), so a hundred
examples take seconds; each runs in a fresh folder that must be unchanged afterwards.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from safecli.cli import app

BASE_TOML = """
[defaults]
hidden = [16]
train_steps = 300
learning_starts = 50
checkpoint_every = 100
buffer_size = 1000
target_update = 100
eval_episodes = 5
final_episodes = 20
seeds = 1
thetas = [0.9]
{extra_defaults}

[presets.tiny]
{extra}
"""

names = st.text("abcdefghijklmnopqrstuvwxyz-_0123456789", min_size=1, max_size=12).filter(
    lambda s: (
        s
        not in {
            "all",
            "continuum",
            "subhunt",
            "navigation",
            "urban",
            "highway",
            "dqn",
            "two-dqn",
            "joint-dqn",
            "vi-dqn",
            "tabular-safety",
        }
    )
)
empty_names = st.sampled_from(["", ",", " ", " , ", ",,,", "\t"])
not_finite = st.sampled_from(["nan", "inf", "-inf", "+nan", "-nan"])
bad_theta = st.one_of(
    st.floats(max_value=-1e-9, allow_nan=False, allow_infinity=False),
    st.floats(min_value=1.0 + 1e-9, allow_nan=False, allow_infinity=False),
    st.sampled_from(["nan", "inf", "-inf"]),
)

# (key, value) pairs for the config's [defaults] that no run can use.
bad_settings = st.one_of(
    st.tuples(
        st.sampled_from(["lr", "grad_clip", "reward_scale", "eps_start", "gamma"]), not_finite
    ),
    st.tuples(st.just("lr"), st.floats(max_value=0, allow_nan=False).map(repr)),
    st.tuples(
        st.sampled_from(["batch_size", "buffer_size", "train_steps", "eval_episodes"]),
        st.integers(max_value=0).map(str),
    ),
    st.tuples(st.just("batch_size"), st.integers(1001, 10**6).map(str)),  # > buffer_size
    st.tuples(st.just("learning_starts"), st.integers(300, 10**6).map(str)),  # >= train_steps
    st.tuples(st.just("learning_starts"), st.integers(max_value=-1).map(str)),
    st.tuples(
        st.sampled_from(["eps_end", "eps_fraction"]),
        st.floats(min_value=1.01, max_value=1e6).map(repr),
    ),
    st.tuples(st.just("hidden"), st.sampled_from(["[]", "[0]", "[-3, 16]", "[nan]"])),
    st.tuples(st.just("thetas"), st.sampled_from(["[1.5]", "[nan]", "[-0.1]", "[inf]"])),
    st.tuples(names.map(lambda n: "zz_" + n.replace("-", "_")), st.just("1")),  # unknown key
)


@st.composite
def spoil(draw, command: str):
    """One thing wrong: (extra argv, replacement argv items, files to make, config edits)."""
    sweep = command == "sweep-theta"
    kind = draw(
        st.sampled_from(
            [
                "empty-env",
                "empty-algo",
                "unknown-env",
                "unknown-algo",
                "seeds",
                "seed",
                "jobs",
                "theta",
                "typo-option",
                "bad-int",
                "config-file",
                "config-setting",
                "options-key",
                "db",
                "executor",
                "set-unknown",
                "set-type",
                "set-form",
                "theta-word",
            ]
        )
    )
    set_: dict[str, list[str]] = {}
    files: dict[str, bytes | str] = {}
    cfg: dict[str, str] = {}
    extra: list[str] = []
    env_opt = "ENV" if sweep else "--env"
    algo_opt = "--algos" if sweep else "--algo"
    if kind == "empty-env":
        set_[env_opt] = [draw(empty_names)]
    elif kind == "empty-algo":
        set_[algo_opt] = [draw(empty_names)]
    elif kind == "unknown-env":
        set_[env_opt] = [draw(names)]
    elif kind == "unknown-algo":
        set_[algo_opt] = [draw(names)]
    elif kind == "seeds":
        value = draw(st.one_of(st.integers(max_value=0), st.integers(1001, 10**15)))
        extra += ["--seeds", str(value)]
    elif kind == "seed":
        value = draw(st.one_of(st.integers(max_value=-1), st.integers(2**32, 2**70)))
        extra += ["--seed", str(value)]
    elif kind == "jobs":
        value = draw(st.one_of(st.integers(max_value=0), st.integers(257, 10**12)))
        extra += ["--jobs", str(value)]
    elif kind == "theta":
        extra += ["--thetas" if sweep else "--theta", str(draw(bad_theta))]
    elif kind == "typo-option":
        extra += ["--" + draw(names).lstrip("-") + "x"]
    elif kind == "bad-int":
        opt = draw(st.sampled_from(["--jobs", "--seeds"]))
        extra += [opt, draw(st.sampled_from(["abc", "1.5", "", "0x", "one"]))]
    elif kind == "config-file":
        what = draw(
            st.sampled_from(
                [
                    "dir",
                    "fifo",
                    "dev-zero",
                    "binary",
                    "latin-1",
                    "deep",
                    "missing",
                    "not-toml",
                    "huge",
                ]
            )
        )
        files["config"] = what
    elif kind == "config-setting":
        key, value = draw(bad_settings)
        cfg[key] = value
    elif kind == "options-key":
        files["options"] = "zz_" + draw(names).replace("-", "_")  # no real option
    elif kind == "db":
        set_["--db"] = [
            draw(
                st.one_of(
                    st.sampled_from(
                        [
                            "sqlite://",
                            "sqlite:///:memory:",
                            "",
                            "sqlite:///file::memory:?cache=shared&uri=true",
                            "postgresql+psycopg://u:p@ss@localhost/db",
                            "   ",
                        ]
                    ),
                    names,  # not a URL at all
                )
            )
        ]
    elif kind == "executor":
        extra += ["--executor", draw(names.filter(lambda n: n not in ("local", "ray")))]
    elif kind == "set-unknown":  # --set is checked like the file: no such key
        table = draw(st.sampled_from(["defaults", "domains.continuum", "algos.dqn"]))
        extra += ["--set", f"{table}.zz_{draw(names).replace('-', '_')}=1"]
    elif kind == "set-type":
        key = draw(st.sampled_from(["defaults.lr", "domains.continuum.batch_size"]))
        extra += ["--set", f"{key}={draw(st.sampled_from(['abc', 'true', '[1]', '-3']))}"]
    elif kind == "set-form":
        extra += ["--set", draw(st.sampled_from(["lr", "=1", "defaults..lr=1", ""]))]
    else:  # theta-word: a θ that is not a number
        extra += ["--theta", draw(st.sampled_from(["high", "0.9,x", ",", "1e"]))]
    return set_, extra, files, cfg


def _write_config(folder: Path, files: dict, cfg: dict) -> str:
    what = files.get("config")
    path = folder / "experiments.toml"
    defaults = "\n".join(f"{k} = {v}" for k, v in cfg.items())
    extra = ""
    if "options" in files:
        extra = f"[presets.tiny.domains.continuum.options]\n{files['options']} = 1\n"
    text = BASE_TOML.format(extra_defaults=defaults, extra=extra)
    if what is None:
        path.write_text(text)
    elif what == "dir":
        path.mkdir()
    elif what == "fifo":
        os.mkfifo(path)
    elif what == "dev-zero":
        return "/dev/zero"
    elif what == "binary":
        path.write_bytes(b"\x00\x01toml\xff" * 10)
    elif what == "latin-1":
        path.write_bytes(text.encode() + "# café\n".encode("latin-1"))
    elif what == "deep":
        path.write_text(text + "deep = " + "[" * 40 + "]" * 40 + "\n")
    elif what == "missing":
        return str(folder / "absent.toml")
    elif what == "not-toml":
        path.write_text(text + "\n[[[broken\n")
    elif what == "huge":
        path.write_text(text + "#" * (1 << 20) + "\n")
    return str(path)


def _tree(folder: Path) -> dict[str, int]:
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            out[str(p.relative_to(folder))] = p.lstat().st_size if p.is_file() else -1
    return out


@contextlib.contextmanager
def _inside(folder: Path):
    here = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(here)


@settings(
    max_examples=100,
    deadline=None,  # the first example imports the library
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,  # the same examples on every run: a failure is reproducible
    database=None,
)
@given(
    command=st.sampled_from(["run", "sweep-theta"]),
    data=st.data(),
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(command, data):
    spoils = data.draw(st.lists(spoil(command), min_size=1, max_size=3))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        files: dict = {}
        cfg: dict = {}
        for _, _, f, c in spoils:
            files.update(f)
            cfg.update(c)
        config = _write_config(folder, files, cfg)
        opts = {
            "ENV": ["continuum"],
            "--env": ["continuum"],
            "--algo": ["dqn"],
            "--algos": ["dqn"],
            "--db": [f"sqlite:///{folder / 'db' / 'r.db'}"],
        }
        extra: list[str] = []
        for set_, ex, _, _ in spoils:
            opts.update(set_)
            extra += ex
        if command == "run":
            argv = ["run", "--env", *opts["--env"], "--algo", *opts["--algo"]]
        else:
            argv = ["sweep-theta", *opts["ENV"], "--algos", *opts["--algos"]]
        argv += ["--preset", "tiny", "--config", config, "--db", *opts["--db"], "-q", *extra]
        before = _tree(folder)
        env = {"SAFECLI_DB": None, "SAFECLI_RESULTS": str(folder / "results"), "COLUMNS": "200"}
        with _inside(folder):
            res = CliRunner().invoke(app, argv, env=env)
        lines = res.stderr.strip().splitlines()
        assert res.exit_code == 2, (argv, res.stderr, res.exception)
        assert len(lines) == 1 and lines[0].startswith("safecli: error: "), (argv, res.stderr)
        assert "Traceback" not in res.stderr and res.stdout == ""
        assert _tree(folder) == before, argv


def test_usage_errors_of_click_are_one_line_too():
    runner = CliRunner()
    for argv in (
        ["run", "--no-such-option"],
        ["nosuchcommand"],
        ["report"],
        ["run", "--jobs", "many"],
        ["status", "--json", "extra"],
    ):
        res = runner.invoke(app, argv)
        lines = res.stderr.strip().splitlines()
        assert res.exit_code == 2 and len(lines) == 1, (argv, res.stderr)
        assert lines[0].startswith("safecli: error: ") and "╭" not in res.stderr


def test_report_out_that_is_a_file_is_refused(tmp_path):
    target = tmp_path / "a-file"
    target.write_text("x")
    res = CliRunner().invoke(
        app, ["report", "table1", "--out", str(target), "--db", f"sqlite:///{tmp_path}/x.db"]
    )
    assert res.exit_code == 2
    assert res.stderr.strip() == f"safecli: error: --out {target}: not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]
