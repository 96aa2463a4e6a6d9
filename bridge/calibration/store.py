"""Calibration files: one small TOML file, written atomically (temp file + rename) so a crash
or a full disk never leaves a half-written calibration behind."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import tempfile
from pathlib import Path

from bridge.calibration.model import CalibrationSet

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib


class CalibrationFileError(ValueError):
    """A calibration file that cannot be read, with the reason and the file's path."""


def _format_value(value: object) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    raise TypeError(f"cannot write {value!r} to a calibration file")


def dumps(calibration: CalibrationSet) -> str:
    lines = ["# imu-bridge calibration (body frame FRD; see bridge/calibration/model.py)", ""]
    lines.append("[calibration]")
    for f in dataclasses.fields(calibration):
        lines.append(f"{f.name} = {_format_value(getattr(calibration, f.name))}")
    return "\n".join(lines) + "\n"


def loads(text: str, source: str = "<string>") -> CalibrationSet:
    try:
        table = tomllib.loads(text).get("calibration")
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationFileError(f"{source}: not valid TOML: {exc}") from None
    if not isinstance(table, dict):
        raise CalibrationFileError(f"{source}: expected a [calibration] table")
    known = {f.name: f for f in dataclasses.fields(CalibrationSet)}
    values: dict[str, object] = {}
    for key, value in table.items():
        if key not in known:
            raise CalibrationFileError(
                f"{source}: unknown key {key!r}; expected one of {', '.join(known)}"
            )
        default = getattr(CalibrationSet(), key)
        if isinstance(default, tuple):
            if not (isinstance(value, list) and len(value) == len(default)):
                raise CalibrationFileError(
                    f"{source}: {key} must be a list of {len(default)} numbers, got {value!r}"
                )
            try:
                values[key] = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise CalibrationFileError(f"{source}: {key} must hold numbers") from None
        else:
            if not isinstance(value, (int, float)):
                raise CalibrationFileError(f"{source}: {key} must be a number, got {value!r}")
            values[key] = float(value)
    return CalibrationSet(**values)  # type: ignore[arg-type]


def load(path: str | os.PathLike[str]) -> CalibrationSet:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationFileError(f"calibration file {p} not found") from None
    except OSError as exc:
        raise CalibrationFileError(f"cannot read calibration file {p}: {exc.strerror}") from None
    return loads(text, str(p))


def save(calibration: CalibrationSet, path: str | os.PathLike[str]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(dumps(calibration))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
