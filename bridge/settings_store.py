"""Where the settings live between runs: the config file and the calibration file, changed one
parameter or one calibration at a time, written atomically, never overwritten blindly.

The pipeline opens a ``SettingsStore`` at start (a corrupt file is an error that names it),
builds from ``store.settings()`` plus the command-line overrides, and hands every change to
the store, which writes the file first and answers with what is now in force:

- ``set_parameter(settings, name, value)`` for PARAM_SET: a calibration term or CAL_VERSION
  goes to the calibration file, anything else to the config file;
- ``apply_calibration(calibration, kind)`` when a calibration finished (a new version);
- ``roll_back(version)`` for a rollback command.

Each change is read-modify-write on the file as it is on disk now: the one changed value is
applied to what the file holds (not to the running settings), so command-line overrides never
end up in the config file, and edits made to a file while the bridge runs are kept. A file
that has become unreadable or corrupt, a read-only file (no write permission bits) and any
failed write raise ``SettingsWriteError`` naming the file and the reason; the old file is left
as it was and nothing changes, so the caller can refuse the change (PARAM_SET echoes the old
value) or apply it for this run only and say it was not saved.

A value that is wrong in itself is refused before any file is touched, with ``ValueError``:
a parameter outside its range, NaN, infinite or a boolean (``bridge.parameters``), a
calibration set with a term outside its sane range (``CalibrationSet.problems``). Such a set
is never put in force, not even for this run.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
from collections.abc import Callable
from pathlib import Path

from bridge.calibration.model import CalibrationSet
from bridge.calibration.store import (
    CalibrationFileError,
    CalibrationHistory,
    load_history,
    save_history,
    utc_now,
)
from bridge.config import Config, ConfigError, load_config, save_config
from bridge.parameter_table import ParameterTable
from bridge.parameters import CAL_VERSION, apply_parameter, is_calibration_parameter
from bridge.parameters import parameter_table as build_parameter_table
from bridge.records import CalibrationKind
from bridge.settings import DEFAULT_PIPELINE_SETTINGS, PipelineSettings


class SettingsWriteError(Exception):
    """A change that could not be saved: the file and the reason. The old file is untouched
    and the store's state unchanged."""


class SettingsStore:
    """The config file and the calibration file of one bridge. Either path may be None: that
    part is kept in memory only (tests, a bridge run without files)."""

    def __init__(
        self,
        config: Config,
        history: CalibrationHistory,
        config_path: Path | None,
        calibration_path: Path | None,
        clock: Callable[[], dt.datetime] = utc_now,
    ) -> None:
        self._config = config
        self._history = history
        self.config_path = config_path
        self.calibration_path = calibration_path
        self._clock = clock

    @classmethod
    def open(
        cls,
        config_path: str | os.PathLike[str] | None = None,
        calibration_path: str | os.PathLike[str] | None = None,
        clock: Callable[[], dt.datetime] = utc_now,
        missing_ok: bool = False,
    ) -> SettingsStore:
        """Read both files. ``config_path`` None: the default location, where a missing file
        means the defaults; a file given by name must exist unless ``missing_ok`` (then the
        first change creates it). ``calibration_path`` None: the config's
        ``calibration_file``, else the default; a missing calibration file is a device never
        calibrated. ConfigError or CalibrationFileError for a file that cannot be read,
        naming it."""
        config = load_config(config_path, missing_ok=missing_ok)
        cal_path = (
            Path(calibration_path).expanduser() if calibration_path else config.calibration_path
        )
        history = load_history(cal_path, missing_ok=True)
        return cls(config, history, config.path, cal_path, clock)

    @classmethod
    def in_memory(
        cls,
        settings: PipelineSettings = DEFAULT_PIPELINE_SETTINGS,
        history: CalibrationHistory | None = None,
        clock: Callable[[], dt.datetime] = utc_now,
    ) -> SettingsStore:
        """A store that writes no file."""
        if history is None:
            history = CalibrationHistory.fresh()
        return cls(Config(settings), history, None, None, clock)

    @property
    def history(self) -> CalibrationHistory:
        """The calibration sets kept and the version in force."""
        return self._history

    @property
    def file_settings(self) -> PipelineSettings:
        """What the config file holds (the identity calibration in it)."""
        return self._config.settings

    def settings(self) -> PipelineSettings:
        """The config file's settings with the calibration in force."""
        return dataclasses.replace(self._config.settings, calibration=self._history.calibration)

    def parameter_table(self, settings: PipelineSettings) -> ParameterTable:
        """The parameters of the running ``settings``, CAL_VERSION from the history."""
        return build_parameter_table(settings, self._history)

    def problems(self) -> list[str]:
        """Why changes would not be saved (a read-only file or folder), for a warning at
        start; empty when both files can be written."""
        found = []
        for label, path in (("config", self.config_path), ("calibration", self.calibration_path)):
            if path is not None:
                why = _unwritable(path)
                if why:
                    found.append(f"{label} file {path}: {why}; changes will not be saved")
        return found

    # --- changes -------------------------------------------------------------------------

    def set_parameter(
        self, settings: PipelineSettings, name: str, value: float
    ) -> PipelineSettings:
        """The running ``settings`` with parameter ``name`` set to ``value``, saved first.
        ValueError: the value is refused (unknown name, type, range, the settings' own
        checks); SettingsWriteError: it could not be saved. Either way nothing changed."""
        running = apply_parameter(settings, name, value, self._history)
        if is_calibration_parameter(name):
            running.calibration.check()
            on_disk = self._reload_history(name)
            if name == CAL_VERSION:
                history = on_disk.rolled_back(int(value))
            else:
                base = dataclasses.replace(settings, calibration=on_disk.calibration)
                edited = apply_parameter(base, name, value).calibration
                history = on_disk.amended(edited, self._clock())
            self._save_history(history, name)
            return dataclasses.replace(running, calibration=history.calibration)
        config = self._reload_config(name)
        new_config = dataclasses.replace(
            config, settings=apply_parameter(config.settings, name, value)
        )
        self._save_config(new_config, name)
        return running

    def apply_calibration(
        self, calibration: CalibrationSet, kind: CalibrationKind | str
    ) -> CalibrationHistory:
        """Put a new calibration set in force as a new version (the sets before it stay
        kept) and save it; returns the new history (its ``calibration`` is ``calibration``).
        ValueError, before anything is written, when a term is out of its range or not a
        finite number (``CalibrationSet.check``)."""
        calibration.check()
        history = self._reload_history("the calibration").applied(calibration, kind, self._clock())
        self._save_history(history, "the calibration")
        return history

    def roll_back(self, version: int | None = None) -> CalibrationHistory:
        """Put kept ``version`` back in force (None: the newest one older than the current)
        and save; ValueError when there is none."""
        history = self._reload_history("the rollback").rolled_back(version)
        self._save_history(history, "the rollback")
        return history

    def save_settings(self, settings: PipelineSettings) -> None:
        """Write ``settings`` as the whole config file (what differs from the defaults);
        the calibration file is not touched."""
        config = self._reload_config("the settings")
        self._save_config(dataclasses.replace(config, settings=settings), "the settings")

    # --- files ---------------------------------------------------------------------------

    def _reload_history(self, what: str) -> CalibrationHistory:
        if self.calibration_path is None:
            return self._history
        try:
            return load_history(self.calibration_path, missing_ok=True)
        except CalibrationFileError as exc:
            raise SettingsWriteError(f"not saving {what}: {exc}; fix or remove the file") from None

    def _save_history(self, history: CalibrationHistory, what: str) -> None:
        if self.calibration_path is not None:
            _check_writable(self.calibration_path, what)
            try:
                save_history(history, self.calibration_path)
            except OSError as exc:
                raise SettingsWriteError(_failed(what, self.calibration_path, exc)) from None
        self._history = history

    def _reload_config(self, what: str) -> Config:
        if self.config_path is None:
            return self._config
        try:
            config = load_config(self.config_path, missing_ok=True)
        except ConfigError as exc:
            raise SettingsWriteError(f"not saving {what}: {exc}; fix or remove the file") from None
        return config

    def _save_config(self, config: Config, what: str) -> None:
        if self.config_path is not None:
            _check_writable(self.config_path, what)
            try:
                save_config(config.settings, self.config_path, config.calibration_file)
            except OSError as exc:
                raise SettingsWriteError(_failed(what, self.config_path, exc)) from None
        self._config = config


def _unwritable(path: Path) -> str:
    """Why ``path`` cannot be (re)written, or "" when it can."""
    if path.exists():
        if path.stat().st_mode & 0o222 == 0:
            return "the file is read-only"
        if not os.access(path, os.W_OK):
            return "no permission to write the file"
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        return f"{folder} is not a folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"no permission to write in {folder}"
    return ""


def _check_writable(path: Path, what: str) -> None:
    why = _unwritable(path)
    if why:
        raise SettingsWriteError(f"cannot save {what} to {path}: {why}")


def _failed(what: str, path: Path, exc: OSError) -> str:
    return f"cannot save {what} to {path}: {exc.strerror or exc}"
