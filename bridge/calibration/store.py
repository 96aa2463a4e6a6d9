"""Calibration files: the set in force and the last few before it, each with a version number,
the UTC time it was made and what was calibrated, written atomically.

Applying a calibration never loses the previous one: the file keeps the current set plus the
``KEEP_PREVIOUS`` (5) sets before it, and any kept version can be put back in force (the
``CAL_VERSION`` parameter, ``bridge.parameters``). Versions number the sets in the order they
were made, from 0, the identity set of a device never calibrated; rolling back only moves the
pointer, so a later version stays kept and can be rolled forward to again. Edits through
parameters (a ground station writing INS_ACCOFFS_X...) make one new version of kind
"parameters" and amend it while the edits continue, so loading a parameter file does not push
the calibrations out of the history.

The file (format 2)::

    format = 2

    [calibration]                 # the set in force
    version = 7
    kind = "accel"                # a bridge.records.CalibrationKind value, or KIND_*
    time = 2026-03-01T10:00:00Z
    gyro_bias_rads = [0.01, -0.02, 0.0]
    ...                           # the CalibrationSet fields; missing ones are the identity's

    [[history]]                   # the other kept sets, newest version first, same keys
    version = 6
    ...

An old file (format 1, before versions) is a single ``[calibration]`` table of CalibrationSet
fields; it loads as version 1 of kind "imported", and is rewritten in format 2 at the next
change. A file that cannot be read is a ``CalibrationFileError`` naming the file and the key;
it is never overwritten (``save`` refuses).

Reading is defensive, since the file may have been edited by hand, cut short or replaced: only a
regular file is opened (a FIFO is refused, not waited on), at most
``bridge.regular_files.TEXT_FILE_MAX_BYTES`` (1 MB) of it, checked before it is read; text that
is not UTF-8 is refused with the byte offset; every value must be of the right type (a boolean
is not a number), finite and within its term's sane range
(``bridge.calibration.model.CALIBRATION_LIMITS``); errors quote at most a short excerpt of a
bad value. A set with a bad value is never written either (``dumps_history`` refuses it).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import os
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bridge.calibration.model import CALIBRATION_LIMITS, IDENTITY_CALIBRATION, CalibrationSet
from bridge.records import CalibrationKind
from bridge.regular_files import FileTooLarge, NotARegularFile, NotUtf8, excerpt, read_text
from bridge.toml_file import TOMLDecodeError, format_key, format_value, parse, write_atomically

FORMAT = 2
KEEP_PREVIOUS = 5
"""Sets kept besides the one in force."""

KIND_NONE = "none"
"""Version 0: the identity set (never calibrated)."""
KIND_IMPORTED = "imported"
"""The set of an old-format file."""
KIND_PARAMETERS = "parameters"
"""Calibration values written as parameters (PARAM_SET) or by hand."""
KIND_APPLIED = "applied"
"""A whole set put in force from outside a calibration routine (``ApplyCalibration``)."""

KIND_MAX_CHARS = 40
"""What made a set is a short name (it is shown in CAL_VERSION's list of versions)."""

_FIELDS = {f.name: f for f in dataclasses.fields(CalibrationSet)}
_ENTRY_KEYS = ("version", "kind", "time")


class CalibrationFileError(ValueError):
    """A calibration file that cannot be read, with the reason and the file's path; or a set
    that must not be written to one (a term out of its range)."""


def utc_now() -> dt.datetime:
    """Now in UTC, to the second (what the file records)."""
    return dt.datetime.now(dt.timezone.utc).replace(microsecond=0)


@dataclass(frozen=True)
class CalibrationEntry:
    """One kept calibration set: its ``version``, what made it (``kind``) and when (UTC; None
    when unknown, as for an imported old file)."""

    version: int
    calibration: CalibrationSet
    kind: str
    time: dt.datetime | None = None

    def label(self) -> str:
        """How a ground station lists it, e.g. "7: accel, 2026-03-01 10:00 UTC"."""
        when = f", {self.time.astimezone(dt.timezone.utc):%Y-%m-%d %H:%M} UTC" if self.time else ""
        return f"{self.version}: {self.kind}{when}"


@dataclass(frozen=True)
class CalibrationHistory:
    """The kept sets (``entries``, by ascending version) and the version in force.

    Immutable: each change returns a new history, so a caller writes it to the file first and
    keeps it only when the write succeeded.
    """

    entries: tuple[CalibrationEntry, ...]
    current_version: int

    def __post_init__(self) -> None:
        versions = [e.version for e in self.entries]
        if versions != sorted(set(versions)):
            raise ValueError(f"calibration versions must be distinct and ascending: {versions}")
        if self.current_version not in versions:
            raise ValueError(f"calibration version {self.current_version} is not kept")

    @classmethod
    def fresh(cls) -> CalibrationHistory:
        """A device never calibrated: version 0, the identity set."""
        return cls((CalibrationEntry(0, IDENTITY_CALIBRATION, KIND_NONE),), 0)

    @property
    def current(self) -> CalibrationEntry:
        return self.entry(self.current_version)

    @property
    def calibration(self) -> CalibrationSet:
        """The set in force."""
        return self.current.calibration

    @property
    def versions(self) -> tuple[int, ...]:
        return tuple(e.version for e in self.entries)

    def entry(self, version: int) -> CalibrationEntry:
        for e in self.entries:
            if e.version == version:
                return e
        kept = ", ".join(str(v) for v in self.versions)
        raise ValueError(f"calibration version {version} is not kept (kept: {kept})")

    def applied(
        self,
        calibration: CalibrationSet,
        kind: CalibrationKind | str,
        time: dt.datetime | None = None,
    ) -> CalibrationHistory:
        """``calibration`` in force as a new version; the oldest sets beyond the current one and
        ``KEEP_PREVIOUS`` others are dropped."""
        label = kind.value if isinstance(kind, CalibrationKind) else kind
        entry = CalibrationEntry(
            max(self.versions) + 1, calibration, label, time if time else utc_now()
        )
        return _trimmed((*self.entries, entry), entry.version)

    def amended(
        self, calibration: CalibrationSet, time: dt.datetime | None = None
    ) -> CalibrationHistory:
        """``calibration`` in force after an edit through parameters: the current set is amended
        when it is itself the newest set made by such edits, else a new version is made."""
        current = self.current
        if current.kind == KIND_PARAMETERS and current.version == max(self.versions):
            entry = dataclasses.replace(
                current, calibration=calibration, time=time if time else utc_now()
            )
            return CalibrationHistory((*self.entries[:-1], entry), entry.version)
        return self.applied(calibration, KIND_PARAMETERS, time)

    def rolled_back(self, version: int | None = None) -> CalibrationHistory:
        """Kept ``version`` in force (None: the newest version older than the current one).
        ValueError when it is not kept."""
        if version is None:
            older = [v for v in self.versions if v < self.current_version]
            if not older:
                raise ValueError(
                    f"no calibration older than version {self.current_version} is kept"
                )
            version = older[-1]
        self.entry(version)
        return CalibrationHistory(self.entries, version)


def _trimmed(entries: tuple[CalibrationEntry, ...], current: int) -> CalibrationHistory:
    others = [e for e in entries if e.version != current]
    dropped = {e.version for e in others[: max(0, len(others) - KEEP_PREVIOUS)]}
    return CalibrationHistory(tuple(e for e in entries if e.version not in dropped), current)


def dumps_history(history: CalibrationHistory) -> str:
    """The file's text for ``history``; ``CalibrationFileError`` when a kept set has a bad
    value (``CalibrationSet.problems``), so a bad set never reaches the file."""
    for entry in history.entries:
        found = entry.calibration.problems()
        if found:
            raise CalibrationFileError(f"calibration version {entry.version} refused: {found[0]}")
    lines = [
        "# imu-bridge calibration: the set in force and the last few before it (body frame FRD;",
        "# model in bridge/calibration/model.py). Written by the bridge; CAL_VERSION rolls back.",
        f"format = {FORMAT}",
    ]
    current = history.current
    others = sorted(
        (e for e in history.entries if e.version != current.version),
        key=lambda e: e.version,
        reverse=True,
    )
    for title, entry in [("[calibration]", current)] + [("[[history]]", e) for e in others]:
        lines += ["", title, f"version = {entry.version}", f"kind = {format_value(entry.kind)}"]
        if entry.time is not None:
            lines.append(f"time = {format_value(entry.time)}")
        for name in _FIELDS:
            value = getattr(entry.calibration, name)
            lines.append(f"{format_key(name)} = {format_value(value)}")
    return "\n".join(lines) + "\n"


def loads_history(text: str, source: str = "<string>") -> CalibrationHistory:
    try:
        document = parse(text)
    except TOMLDecodeError as exc:
        raise CalibrationFileError(f"{source}: not valid TOML: {exc}") from None
    version = document.get("format", 1)
    if isinstance(version, bool) or not isinstance(version, int):
        raise CalibrationFileError(
            f"{source}: format must be a whole number, got {excerpt(version)}"
        )
    if version == 1:
        table = _table(document, source)
        unknown = sorted(set(document) - {"calibration"})
        if unknown:
            raise CalibrationFileError(f"{source}: unknown key {excerpt(unknown[0])}")
        cal = _calibration(table, source, "[calibration]", set())
        return CalibrationHistory((CalibrationEntry(1, cal, KIND_IMPORTED),), 1)
    if version != FORMAT:
        raise CalibrationFileError(
            f"{source}: format {version} is not one this imu-bridge reads (1 and {FORMAT}); "
            "was it written by a newer version?"
        )
    unknown = sorted(set(document) - {"format", "calibration", "history"})
    if unknown:
        raise CalibrationFileError(f"{source}: unknown key {excerpt(unknown[0])}")
    current = _entry(_table(document, source), source, "[calibration]")
    history = document.get("history", [])
    if not (isinstance(history, list) and all(isinstance(t, dict) for t in history)):
        raise CalibrationFileError(f"{source}: history must be [[history]] tables")
    entries = [current] + [
        _entry(t, source, f"[[history]] #{i + 1}") for i, t in enumerate(history)
    ]
    versions = [e.version for e in entries]
    twice = sorted({v for v in versions if versions.count(v) > 1})
    if twice:
        raise CalibrationFileError(f"{source}: calibration version {twice[0]} appears twice")
    return CalibrationHistory(tuple(sorted(entries, key=lambda e: e.version)), current.version)


def _table(document: dict[str, Any], source: str) -> dict[str, Any]:
    table = document.get("calibration")
    if not isinstance(table, dict):
        raise CalibrationFileError(f"{source}: expected a [calibration] table")
    return table


def _entry(table: dict[str, Any], source: str, where: str) -> CalibrationEntry:
    version = table.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise CalibrationFileError(
            f"{source}: {where} version must be a whole number >= 0, got {excerpt(version)}"
        )
    kind = table.get("kind", "unknown")
    if not (isinstance(kind, str) and kind and len(kind) <= KIND_MAX_CHARS and kind.isprintable()):
        raise CalibrationFileError(
            f"{source}: {where} kind must be a name of at most {KIND_MAX_CHARS} printable "
            f"characters, got {excerpt(kind)}"
        )
    time = table.get("time")
    if time is not None and not (isinstance(time, dt.datetime) and time.tzinfo is not None):
        raise CalibrationFileError(
            f"{source}: {where} time must be a date and time with a zone such as "
            f"2026-03-01T10:00:00Z, got {excerpt(time)}"
        )
    cal = _calibration(table, source, where, set(_ENTRY_KEYS))
    return CalibrationEntry(version, cal, kind, time)


def _calibration(table: dict[str, Any], source: str, where: str, extra: set[str]) -> CalibrationSet:
    values: dict[str, object] = {}
    for key, value in table.items():
        if key in extra:
            continue
        if key not in _FIELDS:
            raise CalibrationFileError(
                f"{source}: {where} unknown key {excerpt(key)}; "
                f"expected one of {', '.join(_FIELDS)}"
            )
        default = getattr(IDENTITY_CALIBRATION, key)
        if isinstance(default, tuple):
            if not (isinstance(value, list) and len(value) == len(default)):
                raise CalibrationFileError(
                    f"{source}: {where} {key} must be a list of {len(default)} numbers, "
                    f"got {excerpt(value)}"
                )
            values[key] = tuple(
                _number(v, source, where, f"{key}[{i}]", key) for i, v in enumerate(value)
            )
        else:
            values[key] = _number(value, source, where, key, key)
    return CalibrationSet(**values)  # type: ignore[arg-type]


def _number(value: object, source: str, where: str, name: str, key: str) -> float:
    """``value`` as an element of term ``key`` (``name``: it, with its index), or an error
    naming the file, the table and the key."""
    why = CALIBRATION_LIMITS[key].problem(value)
    if why is not None:
        if "got" not in why:
            why = f"{why}, got {excerpt(value)}"
        if isinstance(value, float) and not math.isfinite(value):
            why += " (it would turn every sample into nonsense)"
        raise CalibrationFileError(f"{source}: {where} {name} {why}")
    return float(typing.cast(float, value))


def load_history(path: str | os.PathLike[str], missing_ok: bool = False) -> CalibrationHistory:
    """The history in the file at ``path``; a missing file is a fresh history when
    ``missing_ok``, else an error."""
    p = Path(path)
    try:
        text = read_text(p, "calibration file")
    except FileNotFoundError:
        if missing_ok:
            return CalibrationHistory.fresh()
        raise CalibrationFileError(f"calibration file {p} not found") from None
    except NotUtf8 as exc:
        raise CalibrationFileError(str(exc)) from None
    except (NotARegularFile, FileTooLarge) as exc:
        raise CalibrationFileError(exc.strerror) from None
    except OSError as exc:
        raise CalibrationFileError(
            f"cannot read calibration file {p}: {exc.strerror or exc}"
        ) from None
    return loads_history(text, str(p))


def save_history(history: CalibrationHistory, path: str | os.PathLike[str]) -> None:
    """Write ``history`` to ``path`` atomically (``OSError`` leaves the old file as it was)."""
    write_atomically(Path(path), dumps_history(history))


# The single-set interface the CLI and older callers use.


def dumps(calibration: CalibrationSet) -> str:
    """A file holding ``calibration`` alone, as version 1."""
    return dumps_history(CalibrationHistory((CalibrationEntry(1, calibration, KIND_APPLIED),), 1))


def loads(text: str, source: str = "<string>") -> CalibrationSet:
    """The set in force in a calibration file's text (either format)."""
    return loads_history(text, source).calibration


def load(path: str | os.PathLike[str]) -> CalibrationSet:
    """The set in force in the calibration file at ``path``."""
    return load_history(path).calibration


def save(
    calibration: CalibrationSet,
    path: str | os.PathLike[str],
    kind: CalibrationKind | str = KIND_APPLIED,
) -> CalibrationHistory:
    """Put ``calibration`` in force in the file at ``path`` as a new version, keeping the sets
    before it; returns the new history. A file that cannot be read is not overwritten
    (``CalibrationFileError``)."""
    history = load_history(path, missing_ok=True).applied(calibration, kind)
    save_history(history, path)
    return history
