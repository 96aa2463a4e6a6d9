"""The bridge's TOML files (config, calibration): reading, writing values, atomic replacement.

Python reads TOML (``tomllib``) but cannot write it; the files hold only numbers, booleans,
strings, lists of those and UTC times, which ``format_value`` writes in a form ``tomllib``
reads back exactly (floats by ``repr``, which round-trips).

``write_atomically`` replaces a file so that a crash, a full disk or a read-only folder never
leaves a half-written or empty file behind: the text goes to a temporary file in the same
folder, is flushed and fsynced, then renamed over the old file (``os.replace`` is atomic on
POSIX and Windows), and the folder is fsynced so the rename itself survives a power cut. Any
failure raises ``OSError`` with the old file untouched and the temporary file removed.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


class TOMLDecodeError(ValueError):
    """Text that is not a TOML document the bridge can read; the message says where."""


def parse(text: str) -> dict[str, Any]:
    """The TOML document ``text`` as a dict; ``TOMLDecodeError`` for anything ``tomllib``
    cannot read, including values nested so deeply that its parser would exhaust the stack
    (a hostile ``x = [[[[...`` raises RecursionError inside ``tomllib``)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TOMLDecodeError(str(exc)) from None
    except RecursionError:
        raise TOMLDecodeError("arrays or tables nested too deeply") from None


def format_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else format_value(key)


def format_value(value: object) -> str:
    """``value`` as a TOML value: bool, int, float (nan and inf too), str, a UTC datetime, or a
    list or tuple of those."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        # JSON's string escapes are TOML's basic-string escapes; non-ASCII stays as it is.
        # TOML also forbids a raw DEL, which JSON leaves alone.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, dt.datetime):
        if value.tzinfo is None:
            raise ValueError(f"cannot write a time without a time zone: {value!r}")
        return value.astimezone(dt.timezone.utc).isoformat().replace("+00:00", "Z")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to a TOML file")


def write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` (UTF-8) atomically; ``OSError`` leaves the old file as it
        was. A new file (and its folder) is made readable by the user only (``mkstemp``'s 0600); an
    existing one keeps its permissions."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode: int | None = path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mode = None
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    if os.name != "posix":  # pragma: no cover - folders cannot be opened on Windows
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - a folder we wrote into but cannot open
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on folders
        pass
    finally:
        os.close(fd)
