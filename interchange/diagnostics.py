"""USD's diagnostics, captured: never printed raw, turned into one line.

USD reports problems through its own diagnostic system (errors, warnings and status
messages printed to stderr, and ``Tf.ErrorException`` for errors raised into Python).
:func:`usd_quiet` traps all of them for the duration of a block (``Tf.DiagnosticTrap``),
so the command line prints only its own one-line message; :func:`tf_message` is a safe
one-line text of a ``Tf.ErrorException`` even when USD's message holds bytes that are not
UTF-8 (``str()`` of such an exception raises ``UnicodeDecodeError``).
"""
from __future__ import annotations

import contextlib
import re


def _text(get) -> str:
    try:
        s = get()
    except UnicodeDecodeError as e:  # the message quotes the file's own (non-UTF-8) bytes
        s = e.object.decode("utf-8", "replace") if isinstance(e.object, (bytes, bytearray)) else ""
    except Exception:  # noqa: BLE001
        s = ""
    return " ".join(str(s).split())


def _shorten(s: str, n: int = 300) -> str:
    s = s.replace("\ufffd", "?")
    return s if len(s) <= n else s[:n - 3] + "..."


def tf_message(e: BaseException, replace: dict | None = None) -> str:
    """One line for a ``Tf.ErrorException`` (or any exception): the first USD error's
    commentary, with paths in ``replace`` (e.g. a temporary file -> the real output)
    substituted."""
    parts = []
    for a in getattr(e, "args", ()) or ():
        t = _text(lambda: a.commentary) if type(a).__name__ == "Error" else _text(lambda: str(a))
        if t:
            parts.append(t)
    if not parts:
        parts = [_text(lambda: str(e)) or type(e).__name__]
    # Skip generic follow-ups ("Failed to open layer") when a specific cause precedes them.
    msg = parts[0]
    m = re.search(r" : '(.*?)'\s*$", msg)
    if m:
        msg = m.group(1)
    for old, new in (replace or {}).items():
        msg = msg.replace(str(old), str(new))
    return _shorten(msg)


@contextlib.contextmanager
def usd_quiet():
    """Trap USD diagnostics (errors, warnings, status) raised in the block: they are
    dismissed instead of printed. Errors raised into Python still raise. A no-op when USD
    is not installed."""
    try:
        from pxr import Tf
        trap_cls = getattr(Tf, "DiagnosticTrap", None)
    except ImportError:  # pragma: no cover - usd-core is a dependency
        trap_cls = None
    if trap_cls is None:
        yield None
        return
    with trap_cls() as trap:
        try:
            yield trap
        finally:
            with contextlib.suppress(Exception):
                trap.Clear()
