"""A database password is never shown, whichever way the URL carries it and wherever the
URL is shown: stderr (progress and errors), ``status``, ``status --json``, ``index.html``
and the runs table.

Forms: the userinfo (``user:pw@``), the ``password=`` query parameter, a password holding
``@ : / ?`` percent-encoded in either place, and a raw ``@`` in the password (refused, and
the refusal does not show it either). Needs the PostgreSQL test server.
"""

# ruff: noqa: F811  (the fixtures imported from pg_fixtures are used as arguments)

from __future__ import annotations

import json
import uuid
from pathlib import Path
from urllib.parse import quote

import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from typer.testing import CliRunner

from safecli.cli import app
from safecli.store.engine import make_engine
from safecli.store.urls import mask_url, scrub
from tests.pg_fixtures import pg_server  # noqa: F401

PLAIN = "secretpw"
SPECIAL = "Sp@ss:w/rd?x"  # every character a URL parser trips over

TOML = """
[defaults]
hidden = [16]
train_steps = 200
learning_starts = 50
checkpoint_every = 100
buffer_size = 500
target_update = 100
eval_episodes = 5
final_episodes = 10
seeds = 1

[presets.tiny]
"""


def _spellings(password: str) -> set[str]:
    """The password as typed and as a URL encodes it: none may appear anywhere."""
    return {password, quote(password, safe=""), quote(password)} - {""}


@pytest.fixture(scope="module")
def role(pg_server):
    """A login role whose password holds every special character, owning a fresh database."""
    admin = create_engine(
        make_url(pg_server.url).set(database="postgres"), isolation_level="AUTOCOMMIT"
    )
    name = f"mask_{uuid.uuid4().hex[:8]}"
    with admin.connect() as conn:
        conn.execute(text(f"CREATE ROLE {name} LOGIN PASSWORD '{SPECIAL}'"))
        conn.execute(text(f'CREATE DATABASE "{name}" OWNER {name}'))
    yield name
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        conn.execute(text(f"DROP ROLE IF EXISTS {name}"))
    admin.dispose()


def _forms(pg_server, role: str) -> list[tuple[str, str, str]]:
    """(label, URL, password) for each way of giving the password."""
    base = make_url(pg_server.url)
    host = f"{base.host}:{base.port}"
    fresh = pg_server.new_database
    special = quote(SPECIAL, safe="")
    return [
        ("userinfo", fresh(), PLAIN),
        (
            "query",
            f"postgresql+psycopg://{base.username}@{host}/{_name(fresh())}?password={PLAIN}",
            PLAIN,
        ),
        ("encoded userinfo", f"postgresql+psycopg://{role}:{special}@{host}/{role}", SPECIAL),
        (
            "encoded query",
            f"postgresql+psycopg://{role}@{host}/{role}?sslmode=disable&password={special}",
            SPECIAL,
        ),
    ]


def _name(url: str) -> str:
    return make_url(url).database


def _assert_hidden(where: str, output: str, password: str) -> None:
    for s in _spellings(password):
        assert s not in output, f"password ({s!r}) shown in {where}: {output[:300]}"


def _runs_table(url: str) -> str:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(text("SELECT * FROM runs")).all()
            info = conn.execute(text("SELECT * FROM schema_info")).all()
    finally:
        engine.dispose()
    return repr(rows) + repr(info)


def test_every_password_form_is_hidden_on_every_output_path(pg_server, role, tmp_path):
    runner = CliRunner()
    config = tmp_path / "experiments.toml"
    config.write_text(TOML)
    for label, url, password in _forms(pg_server, role):
        env = {"SAFECLI_DB": None, "SAFECLI_RESULTS": str(tmp_path / "results"), "COLUMNS": "300"}
        run = runner.invoke(
            app,
            [
                "run",
                "--env",
                "continuum",
                "--algo",
                "dqn",
                "--preset",
                "tiny",
                "--config",
                str(config),
                "--db",
                url,
            ],
            env=env,
        )
        assert run.exit_code == 0, (label, run.stderr, run.exception)
        assert "job(s) → postgresql+psycopg://" in run.stderr and "***" in run.stderr
        _assert_hidden(f"{label}: run's progress", run.stdout + run.stderr, password)

        status = runner.invoke(app, ["status", "--db", url], env=env)
        assert status.exit_code == 0 and "***" in status.stdout, (label, status.stderr)
        _assert_hidden(f"{label}: status", status.stdout + status.stderr, password)

        shown = runner.invoke(app, ["status", "--json", "--db", url], env=env)
        assert shown.exit_code == 0
        assert "***" in json.loads(shown.stdout)["db"]
        _assert_hidden(f"{label}: status --json", shown.stdout, password)

        from safecli.report.html import write_index

        out = tmp_path / label
        out.mkdir()
        engine = make_engine(url, create=False)
        page = write_index(out, engine, pd.DataFrame(), [], [])
        engine.dispose()
        html = Path(page).read_text()
        assert "***" in html
        _assert_hidden(f"{label}: index.html", html, password)
        _assert_hidden(f"{label}: runs table", _runs_table(url), password)

        # An error that names the database: one line on stderr, the password hidden.
        broken = url.replace(f"/{_name(url)}", "/no_such_database_here", 1)
        error = runner.invoke(app, ["status", "--db", broken], env=env)
        assert error.exit_code == 2 and len(error.stderr.strip().splitlines()) == 1, label
        assert "***" in error.stderr
        _assert_hidden(f"{label}: an error on stderr", error.stderr, password)


def test_a_raw_at_in_the_password_is_refused_without_showing_it(tmp_path):
    url = f"postgresql+psycopg://someone:{SPECIAL}@localhost:5432/db"
    for argv in (["status", "--db", url], ["run", "--env", "continuum", "--db", url]):
        res = CliRunner().invoke(app, argv, env={"SAFECLI_DB": None})
        assert res.exit_code == 2
        (line,) = res.stderr.strip().splitlines()
        assert "percent-encode" in line
        for piece in ("ss:w", "w/rd", "rd?x", "Sp@ss"):
            assert piece not in line, line


@pytest.mark.parametrize(
    "url,password",
    [
        ("postgresql+psycopg://u:pw1@h/db", "pw1"),
        ("postgresql+psycopg://u@h/db?password=pw2&sslmode=require", "pw2"),
        ("postgresql+psycopg://u@h/db?sslmode=require&PASSWORD=pw3", "pw3"),
        ("postgresql://u:p%40w%3A4@h:5/db", "p@w:4"),
        ("postgresql://u:p@w@h/db", "p@w"),
        ("postgresql://u:a/b?c@h/db", "a/b?c"),
    ],
)
def test_mask_and_scrub_hide_each_form(url, password):
    masked = mask_url(url)
    assert "***" in masked
    _assert_hidden("mask_url", masked, password)
    message = f"could not connect to {url}: password {password} rejected ({quote(password)})"
    _assert_hidden("scrub", scrub(message, url), password)


# ---- masking by URL component (no server needed) ------------------------------------------
SECRET_TEXT = st.text(
    alphabet=st.characters(codec="ascii", exclude_categories=("Cc",)), min_size=1, max_size=12
)


@settings(max_examples=200, deadline=None)
@given(password=SECRET_TEXT, key_pass=SECRET_TEXT, key=st.sampled_from(["sslpassword", "password",
       "SSLPassword", "oauth_client_secret"]))  # fmt: skip
def test_masking_replaces_exactly_the_secret_components(password, key_pass, key):
    url = (
        f"postgresql+psycopg://user:{quote(password, safe='')}@db.example:5432/plugin"
        f"?sslmode=require&{key}={quote(key_pass, safe='')}&application_name=p"
    )
    want = (
        "postgresql+psycopg://user:***@db.example:5432/plugin"
        f"?sslmode=require&{key}=***&application_name=p"
    )
    assert mask_url(url) == want
    # A secret that is itself a word of the message is masked there too (by design).
    assume({password, key_pass}.isdisjoint({"cannot", "reach", "timeout"}))
    assert scrub(f"cannot reach {url}: timeout", url) == f"cannot reach {want}: timeout"


@settings(max_examples=200, deadline=None)
@given(password=st.text(alphabet="plugin", min_size=1, max_size=3))
def test_scrub_never_edits_a_word_that_merely_contains_the_password(password):
    url = f"postgresql://u:{password}@h/db"
    message = "plugin loading failed; see the plugins folder"
    assert scrub(message, url) == message


def test_a_password_quoted_alone_by_a_driver_is_still_masked():
    url = "postgresql://u:hunter2@h/db?sslpassword=keypass"
    message = "auth failed (password hunter2); key passphrase keypass rejected: host=h password=x"
    out = scrub(message, url)
    assert "hunter2" not in out and "keypass" not in out and "password=x" not in out
    assert out.startswith("auth failed (password ***)")
