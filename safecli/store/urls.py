"""Database URLs as users type them: where a password can hide, and how to never show it.

A libpq/SQLAlchemy URL carries a password in three ways: the userinfo
(``postgresql://user:pw@host/db``, possibly percent-encoded), a ``password=`` query
parameter (``postgresql://user@host/db?password=pw``), and a raw ``@`` inside the
userinfo's password (``user:p@ss@host``), which SQLAlchemy's parser splits at the *first*
``@`` and so would show half of the password as the host. Masking works on the text as
typed rather than on SQLAlchemy's rendering, so every one of these is hidden; `scrub`
removes the same secrets from any message that might quote them (a driver error, a parse
error that repeats the URL).
"""

from __future__ import annotations

import re
from urllib.parse import quote, quote_plus, unquote, unquote_plus

MASK = "***"
_QUERY_PASSWORD = re.compile(r"(?i)([?&]password=)([^&#]*)")
_QUERY_START = re.compile(r"[?&][A-Za-z_]+=")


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
    """``url`` with every password form replaced by ``***``; nothing else changes."""
    text = str(url)
    span = _userinfo_span(text)
    if span is not None and span[1] > span[0]:
        text = text[: span[0]] + MASK + text[span[1] :]
    text = _QUERY_PASSWORD.sub(lambda m: m.group(1) + MASK, text)
    for secret in url_secrets(url):
        text = text.replace(secret, MASK)
    return text


def url_secrets(url) -> list[str]:
    """Every spelling of every password ``url`` carries (raw, decoded, encoded), longest
    first, so replacing them in order never leaves a tail of a longer one behind."""
    raw: list[str] = []
    text = str(url)
    password = getattr(url, "password", None)  # a SQLAlchemy URL object
    if password:
        raw.append(str(password))
    query = getattr(url, "query", None)
    if query:
        value = query.get("password")
        raw.extend([value] if isinstance(value, str) else list(value or ()))
    span = _userinfo_span(text)
    if span is not None:
        raw.append(text[span[0] : span[1]])
    raw.extend(m.group(2) for m in _QUERY_PASSWORD.finditer(text))
    out: set[str] = set()
    for secret in raw:
        if not secret:
            continue
        out.update({secret, unquote(secret), unquote_plus(secret)})
        out.update({quote(secret, safe=""), quote(secret), quote_plus(secret)})
    out.discard("")
    out.discard(MASK)
    return sorted(out, key=len, reverse=True)


def scrub(message: str, *urls) -> str:
    """``message`` with each URL shown masked and each of their passwords replaced."""
    for url in urls:
        if url is None:
            continue
        text = str(url)
        if text:
            message = message.replace(text, mask_url(text))
        for secret in url_secrets(url):
            message = message.replace(secret, MASK)
    return message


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
