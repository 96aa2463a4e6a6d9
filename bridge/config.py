"""The settings tree as one TOML config file, and command-line overrides on top of it.

The file has one table per stage, each holding only the settings that differ from the
defaults (a missing key is the default, so a later version's better default reaches every
user who did not choose otherwise)::

    calibration_file = "~/imu/calibration.toml"   # optional (default below); a relative path
                                                  # starts from this file's folder
    [pipeline]                 # PipelineSettings' own fields: fmt, estimator, timeouts
    estimator = "report2015"
    [units]                    # UnitsSettings: board_orientation = "ROLL_180_YAW_90", ...
    [timebase]                 # TimebaseSettings
    [endpoint]                 # EndpointSettings: outputs = ["udpout:127.0.0.1:14550"], rates
    [ekf]                      # EkfSettings
    [report2015]               # Report2015Settings

The calibration set is not here: it lives in the calibration file
(``bridge.calibration.store``). The default location is
``platformdirs.user_config_dir("imu-bridge")`` (``~/.config/imu-bridge/config.toml`` on Linux),
with ``calibration.toml`` beside it; ``imu-bridge run --config FILE`` reads another.

Every value is checked against its field's type and its metadata (``bridge.settings_meta``):
an unknown table or key, a wrong type (a number for a boolean, a boolean for a number, 2.5
for a whole number), a non-finite number or one outside the field's range is a ``ConfigError``
that names the file, the table and the key, and says what was expected. The same checks apply
to command-line overrides (``apply_overrides``). Only a regular file of at most
``bridge.regular_files.TEXT_FILE_MAX_BYTES`` (1 MB) is read (a FIFO is refused, not waited on),
text that is not UTF-8 is refused with the byte offset, and an error quotes at most a short
excerpt of a bad value.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import os
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import platformdirs

from bridge.regular_files import FileTooLarge, NotARegularFile, NotUtf8, excerpt, read_text
from bridge.settings import (
    DEFAULT_PIPELINE_SETTINGS,
    PipelineSettings,
    field_meta,
)
from bridge.settings_meta import SettingMeta
from bridge.toml_file import TOMLDecodeError, format_key, format_value, parse, write_atomically

APP_NAME = "imu-bridge"
CONFIG_FILE_NAME = "config.toml"
CALIBRATION_FILE_NAME = "calibration.toml"
PIPELINE_SECTION = "pipeline"
CALIBRATION_FILE_KEY = "calibration_file"
_SECTION_ORDER = ("units", "timebase", "endpoint", "ekf", "report2015")
"""The tables in data-flow order (any added to PipelineSettings come after them)."""


class ConfigError(ValueError):
    """A config file or override that cannot be used: where (file, table, key) and why."""


def default_config_path() -> Path:
    """``platformdirs.user_config_dir("imu-bridge")/config.toml``."""
    return Path(platformdirs.user_config_dir(APP_NAME)) / CONFIG_FILE_NAME


def default_calibration_path() -> Path:
    """``platformdirs.user_config_dir("imu-bridge")/calibration.toml``."""
    return Path(platformdirs.user_config_dir(APP_NAME)) / CALIBRATION_FILE_NAME


@functools.cache
def sections() -> Mapping[str, tuple[str | None, type]]:
    """Config table -> (PipelineSettings attribute, or None for its own fields; class)."""
    found: dict[str, tuple[str | None, type]] = {PIPELINE_SECTION: (None, PipelineSettings)}
    hints = typing.get_type_hints(PipelineSettings)
    nested = [
        f.name
        for f in dataclasses.fields(PipelineSettings)
        if dataclasses.is_dataclass(hints[f.name]) and f.name != "calibration"
    ]
    order = {name: i for i, name in enumerate(_SECTION_ORDER)}
    for name in sorted(nested, key=lambda n: order.get(n, len(order))):
        found[name] = (name, typing.cast(type, hints[name]))
    return found


def _keys(section: str) -> list[str]:
    """The settings a table holds (PipelineSettings' own: its non-dataclass fields)."""
    attr, cls = sections()[section]
    if attr is not None:
        return [f.name for f in dataclasses.fields(cls)]
    nested = {a for a, _ in sections().values() if a is not None} | {"calibration"}
    return [f.name for f in dataclasses.fields(cls) if f.name not in nested]


@dataclass(frozen=True)
class Config:
    """What a config file says: ``settings`` (with the identity calibration: the calibration
    file holds the real one), the ``calibration_file`` as written (None: not given) and the
    file's ``path`` (None: not from a file)."""

    settings: PipelineSettings = DEFAULT_PIPELINE_SETTINGS
    calibration_file: str | None = None
    path: Path | None = None

    @property
    def calibration_path(self) -> Path:
        """The calibration file: ``calibration_file`` (``~`` expanded, relative to the config
        file's folder), else the default location."""
        if not self.calibration_file:
            return default_calibration_path()
        p = Path(self.calibration_file).expanduser()
        if not p.is_absolute() and self.path is not None:
            p = self.path.parent / p
        return p


# --- checking one value ----------------------------------------------------------------------


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _hint(cls: type, name: str) -> Any:
    return _hints(cls)[name]


def convert(cls: type, name: str, value: object, where: str) -> object:
    """``value`` (as TOML or a caller gives it) as field ``name`` of ``cls`` takes it; a
    ConfigError starting with ``where`` says what is wrong."""
    meta = field_meta(cls, name)
    try:
        return _convert(_hint(cls, name), value, meta)
    except _Invalid as exc:
        raise ConfigError(f"{where}: {exc}") from None


class _Invalid(Exception):
    pass


def _convert(tp: Any, value: object, meta: SettingMeta) -> object:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise _Invalid(f"must be a list, got {excerpt(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, meta) for v in value)
        if len(value) != len(args):
            raise _Invalid(f"must be a list of {len(args)} values, got {excerpt(value)}")
        return tuple(_convert(a, v, meta) for a, v in zip(args, value, strict=True))
    if tp is bool:
        if not isinstance(value, bool):
            raise _Invalid(f"must be true or false, got {excerpt(value)}")
        return value
    if tp is str or origin is typing.Literal:
        return _string(tp, value, meta)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Invalid(f"must be a whole number, got {excerpt(value)}")
        return _in_range(value, meta)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Invalid(f"must be a number, got {excerpt(value)}")
        if not math.isfinite(value):
            raise _Invalid(f"must be a finite number, got {excerpt(value)}")
        return _in_range(float(value), meta)
    raise _Invalid(f"cannot be set here (type {tp!r})")


def _string(tp: Any, value: object, meta: SettingMeta) -> str:
    if meta.values:
        # An enumeration (board orientation, estimator): its name, or its parameter number.
        if isinstance(value, int) and not isinstance(value, bool) and value in meta.values:
            return meta.values[value]
        number = meta.label_number(value) if isinstance(value, str) else None
        if number is None:
            names = list(meta.values.values())
            shown = ", ".join(names if len(names) <= 8 else [*names[:6], "..."])
            raise _Invalid(f"must be one of {shown} (or its number), got {excerpt(value)}")
        return meta.values[number]
    if not isinstance(value, str):
        raise _Invalid(f"must be a string, got {excerpt(value)}")
    choices = typing.get_args(tp) if typing.get_origin(tp) is typing.Literal else meta.allowed
    if choices and value not in choices:
        raise _Invalid(f"must be one of {', '.join(map(str, choices))}, got {excerpt(value)}")
    return value


def _in_range(value: float, meta: SettingMeta) -> Any:
    if meta.allowed and value not in meta.allowed:
        raise _Invalid(f"must be one of {', '.join(map(str, meta.allowed))}, got {excerpt(value)}")
    lo, hi = meta.minimum, meta.maximum
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        unit = f" {meta.unit}" if meta.unit else ""
        raise _Invalid(f"must be in {lo:g}..{hi:g}{unit}, got {excerpt(value)}")
    return value


def _expected(keys: list[str], key: str) -> str:
    close = difflib.get_close_matches(key, keys, n=3, cutoff=0.6)
    if close:
        return f"did you mean {' or '.join(close)}?"
    shown = keys if len(keys) <= 12 else [*keys[:12], "..."]
    return f"expected one of {', '.join(shown)}"


# --- whole files -----------------------------------------------------------------------------


def _build(section: str, values: Mapping[str, object], base: PipelineSettings) -> Any:
    attr, _ = sections()[section]
    holder = base if attr is None else getattr(base, attr)
    return dataclasses.replace(holder, **values)


def _assemble(
    per_section: Mapping[str, Mapping[str, object]], base: PipelineSettings, where: str
) -> PipelineSettings:
    changes: dict[str, Any] = {}
    own: dict[str, Any] = {}
    for section, values in per_section.items():
        attr, _ = sections()[section]
        if not values:
            continue
        if attr is None:
            own = dict(values)
            continue
        try:
            changes[attr] = _build(section, values, base)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{where}: [{section}] {exc}") from None
    try:
        return dataclasses.replace(base, **changes, **own)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: [{PIPELINE_SECTION}] {exc}") from None


def loads_config(text: str, source: str = "<string>", path: Path | None = None) -> Config:
    """The config in ``text``; ``source`` names it in errors, ``path`` is where it was read
    (relative calibration paths start from its folder)."""
    try:
        document = parse(text)
    except TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    calibration_file = document.pop(CALIBRATION_FILE_KEY, None)
    if calibration_file is not None and not (
        isinstance(calibration_file, str) and calibration_file.strip()
    ):
        raise ConfigError(f"{source}: {CALIBRATION_FILE_KEY} must be a file path (a string)")
    per_section: dict[str, dict[str, object]] = {}
    for section, table in document.items():
        if section not in sections():
            hint = " (calibration values live in the calibration file)" * (section == "calibration")
            raise ConfigError(
                f"{source}: unknown table or key {excerpt(section)}{hint}; expected "
                f"{CALIBRATION_FILE_KEY} and the tables {', '.join(sections())}"
            )
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {section} must be a table ([{section}])")
        _, cls = sections()[section]
        keys = _keys(section)
        values: dict[str, object] = {}
        for key, value in table.items():
            if key not in keys:
                raise ConfigError(
                    f"{source}: [{section}] unknown key {excerpt(key)}; {_expected(keys, key)}"
                )
            values[key] = convert(cls, key, value, f"{source}: [{section}] {key}")
        per_section[section] = values
    settings = _assemble(per_section, DEFAULT_PIPELINE_SETTINGS, source)
    return Config(settings, calibration_file, path)


def load_config(path: str | os.PathLike[str] | None = None, missing_ok: bool = False) -> Config:
    """The config file at ``path`` (None: the default location, where a missing file means the
    defaults). A missing file given by name is an error unless ``missing_ok``."""
    p = default_config_path() if path is None else Path(path).expanduser()
    try:
        text = read_text(p, "config file")
    except FileNotFoundError:
        if path is None or missing_ok:
            return Config(path=p)
        raise ConfigError(
            f"config file {p} not found (an empty file starts from the defaults; without "
            "--config the user config folder's is used)"
        ) from None
    except NotUtf8 as exc:
        raise ConfigError(str(exc)) from None
    except (NotARegularFile, FileTooLarge) as exc:
        raise ConfigError(exc.strerror) from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror or exc}") from None
    return loads_config(text, str(p), p)


def dumps_config(settings: PipelineSettings, calibration_file: str | None = None) -> str:
    """A config file holding the settings that differ from the defaults (and the calibration
    file's path when given)."""
    lines = [
        "# imu-bridge configuration: only what differs from the defaults (see bridge/config.py).",
        "# The bridge rewrites this file when a parameter is set over MAVLink; comments are lost.",
    ]
    if calibration_file:
        lines.append(f"{CALIBRATION_FILE_KEY} = {format_value(calibration_file)}")
    default = DEFAULT_PIPELINE_SETTINGS
    for section, (attr, _) in sections().items():
        holder = settings if attr is None else getattr(settings, attr)
        base = default if attr is None else getattr(default, attr)
        changed = [
            (key, getattr(holder, key))
            for key in _keys(section)
            if getattr(holder, key) != getattr(base, key)
        ]
        if changed:
            lines += ["", f"[{section}]"]
            lines += [f"{format_key(k)} = {format_value(v)}" for k, v in changed]
    return "\n".join(lines) + "\n"


def save_config(
    settings: PipelineSettings, path: str | os.PathLike[str], calibration_file: str | None = None
) -> None:
    """Write the config file atomically (``OSError`` leaves the old one as it was)."""
    write_atomically(Path(path), dumps_config(settings, calibration_file))


def apply_overrides(
    settings: PipelineSettings, overrides: Mapping[str, object], source: str = "command line"
) -> PipelineSettings:
    """``settings`` with the values a user gave on the command line, checked as the config
    file's are. Keys are "table.key" ("ekf.declination_rad", "endpoint.outputs") or a
    PipelineSettings field ("estimator"); a None value is a flag the user did not give and
    changes nothing, so the file's value stands."""
    per_section: dict[str, dict[str, object]] = {}
    for key, value in overrides.items():
        if value is None:
            continue
        section, _, name = key.rpartition(".")
        section = section or PIPELINE_SECTION
        if section not in sections():
            raise ConfigError(f"{source}: unknown setting {key!r}: no table {section!r}")
        if name not in _keys(section):
            raise ConfigError(
                f"{source}: unknown setting {key!r}; {_expected(_keys(section), name)}"
            )
        _, cls = sections()[section]
        per_section.setdefault(section, {})[name] = convert(cls, name, value, f"{source}: {key}")
    return _assemble(per_section, settings, source)
