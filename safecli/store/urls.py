"""Database URLs as users type them: where a secret can hide, and how to never show it.

A libpq/SQLAlchemy URL carries secrets in two components: the userinfo's password
(``postgresql://user:pw@host/db``, possibly percent-encoded, possibly holding a raw ``@``
that SQLAlchemy's parser would split at) and query parameters that libpq reads as secrets
(``password=``, ``sslpassword=`` — the passphrase of the client key — and
``oauth_client_secret=``, any case). Masking replaces exactly those components of the URL
as typed, and nothing else: a password ``p`` never turns ``plugin`` into ``***lugin``.

`scrub` cleans a message that may quote a URL (a driver or parse error): every URL in it
is masked by component, every ``password=…``-style libpq parameter in conninfo form too,
and a password of the given URLs quoted on its own is masked where it stands as a whole
token — never inside a longer word.
"""

from __future__ import annotations

import re
from urllib.parse import quote, quote_plus, unquote, unquote_plus

MASK = "***"
# libpq's connection parameters that hold secrets (PostgreSQL docs, "Parameter Key
# Words"); ``passwd`` is the MySQL drivers' spelling. Paths (sslkey, passfile) are not.
SECRET_PARAMS = ("password", "sslpassword", "oauth_client_secret", "passwd")
_KEYS = "|".join(SECRET_PARAMS)
_QUERY_SECRET = re.compile(rf"(?i)([?&](?:{_KEYS})=)([^&#]*)")
_QUERY_START = re.compile(r"[?&][A-Za-z_]+=")
# A URL inside a message: a scheme, ://, and everything up to white space or a quote.
_URL_IN_TEXT = re.compile(r"[A-Za-z][A-Za-z0-9+.\-]*://[^\s'\"<>`]+")
# libpq's conninfo form, ``host=h password=pw`` or ``password='p w'``.
_CONNINFO_SECRET = re.compile(rf"(?i)\b((?:{_KEYS})\s*=\s*)('(?:[^'\\]|\\.)*'|[^\s'\"]+)")


def _userinfo_span(url: str) -> tuple[int, int] | None:
    """Start and end (in ``url``) of the password in the userinfo, or None.

    The userinfo ends at the last ``@`` before the query (a host never holds one, and a
    password may hold ``@``, ``/`` or ``?``); the query starts at the first ``?key=``."""
    scheme_end = url.find("://")
    if scheme_end < 0:
        return None
    start = scheme_end + 3
    query = _QUERY_START.search(url, start)
    at = url.rfind("@", start, query.start() if query else len(url))
    if at < 0:
        return None
    colon = url.find(":", start, at)
    if colon < 0:
        return None
    return colon + 1, at


def mask_url(url: str) -> str:
    """``url`` with its userinfo password and each secret query parameter replaced by
    ``***``; every other character stays as it was."""
    text = str(url)
    span = _userinfo_span(text)
    if span is not None and span[1] > span[0]:
        text = text[: span[0]] + MASK + text[span[1] :]
    return _QUERY_SECRET.sub(lambda m: m.group(1) + (MASK if m.group(2) else ""), text)


def url_secrets(url) -> list[str]:
    """Every spelling of every secret ``url`` carries (raw, decoded, encoded), longest
    first, so replacing them in order never leaves a tail of a longer one behind."""
    raw: list[str] = []
    text = str(url)
    password = getattr(url, "password", None)  # a SQLAlchemy URL object
    if password:
        raw.append(str(password))
    query = getattr(url, "query", None)
    for key, value in (query or {}).items():
        if str(key).lower() in SECRET_PARAMS:
            raw.extend([value] if isinstance(value, str) else list(value or ()))
    span = _userinfo_span(text)
    if span is not None:
        raw.append(text[span[0] : span[1]])
    raw.extend(m.group(2) for m in _QUERY_SECRET.finditer(text))
    out: set[str] = set()
    for secret in raw:
        if not secret:
            continue
        out.update({secret, unquote(secret), unquote_plus(secret)})
        out.update({quote(secret, safe=""), quote(secret), quote_plus(secret)})
    out.discard("")
    out.discard(MASK)
    return sorted(out, key=len, reverse=True)


def _whole_token(secret: str) -> re.Pattern:
    """``secret`` where it is not part of a longer word or number."""
    return re.compile(rf"(?<![A-Za-z0-9_]){re.escape(secret)}(?![A-Za-z0-9_])")


def scrub(message: str, *urls) -> str:
    """``message`` with each URL in it masked by component (`mask_url`); outside the URLs,
    each libpq secret parameter in conninfo form masked, and each secret of ``urls``
    masked where it stands as a whole token (a driver quoting it alone)."""
    message = str(message)
    for url in urls:
        if url is None:
            continue
        for form in {str(url), _rendered(url)} - {""}:
            message = message.replace(form, mask_url(form))
    secrets = [s for url in urls if url is not None for s in url_secrets(url)]
    out, last = [], 0
    for m in _URL_IN_TEXT.finditer(message):
        out += [_scrub_text(message[last : m.start()], secrets), mask_url(m.group(0))]
        last = m.end()
    out.append(_scrub_text(message[last:], secrets))
    return "".join(out)


def _scrub_text(text: str, secrets: list[str]) -> str:
    """Text that holds no URL: conninfo secrets, and whole-token secrets."""
    text = _CONNINFO_SECRET.sub(lambda m: m.group(1) + MASK, text)
    for secret in secrets:
        text = _whole_token(secret).sub(MASK, text)
    return text


def _rendered(url) -> str:
    """How SQLAlchemy prints ``url`` in full (it may re-encode what the user typed)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(str(url)).render_as_string(hide_password=False)
    except Exception:  # noqa: BLE001 - not a URL SQLAlchemy reads: nothing to add
        return ""


def password_needs_encoding(url: str) -> bool:
    """True when the userinfo's password holds a raw ``@``, ``/``, ``?`` or ``#``:
    SQLAlchemy and libpq would read part of it as the host, path or query."""
    span = _userinfo_span(url)
    return span is not None and any(c in url[span[0] : span[1]] for c in "@/?#")


def is_sqlite_memory(parsed) -> bool:
    """An in-memory SQLite URL (``sqlite://``, ``:memory:``, ``mode=memory``): each
    process that opens it gets its own private database, gone when it exits."""
    if parsed.get_backend_name() != "sqlite":
        return False
    database = parsed.database or ""
    mode = parsed.query.get("mode", "")
    return (
        database in ("", ":memory:")
        or database.startswith("file::memory:")
        or (mode == "memory" if isinstance(mode, str) else "memory" in mode)
    )


def sqlite_path(parsed) -> str | None:
    """The file a SQLite URL opens (``sqlite:///file:PATH?uri=true`` included); None for
    an in-memory database or another back end."""
    if parsed.get_backend_name() != "sqlite" or is_sqlite_memory(parsed):
        return None
    database = parsed.database or ""
    uri = str(parsed.query.get("uri", "")).lower() in ("true", "1", "yes", "on")
    if uri and database.startswith("file:"):
        rest = database[len("file:") :]
        if rest.startswith("//"):  # file://host/path: the authority is not part of the path
            rest = "/" + rest[2:].split("/", 1)[1] if "/" in rest[2:] else ""
        return unquote(rest) or None
    return database or None
