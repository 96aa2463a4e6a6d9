"""Metadata next to each setting: unit, valid range, MAVLink parameter name; descriptions from
the attribute docstrings that already document every field.

A settings dataclass declares a field as ::

    cutoff_hz: float = setting(0.1, param="R15_CF", unit="Hz", minimum=0.001, maximum=50.0)
    \"\"\"The report's ``cf``: cutoff of the complementary yaw low-pass, Hz.\"\"\"

``setting`` is ``dataclasses.field(default=...)`` with a ``SettingMeta`` in the field's
metadata, so the default, and everything built from the class, stays exactly as before. The
config file (``bridge.config``) checks values against the range, and the MAVLink parameters
(``bridge.parameters``) and their QGroundControl metadata are generated from the same place.

This module imports nothing of the bridge: every stage may use it without learning of another.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import itertools
import re
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")

META_KEY = "imu_bridge"
"""The key of a ``SettingMeta`` in ``dataclasses.Field.metadata``."""

BOOL_VALUES: Mapping[int, str] = {0: "Disabled", 1: "Enabled"}
"""How a boolean setting reads as an INT32 parameter (ArduPilot's words)."""


@dataclass(frozen=True)
class SettingMeta:
    """What a setting's value may be and how it is served as a MAVLink parameter.

    ``minimum``/``maximum`` are inclusive and apply to each element of a tuple; ``allowed`` lists
    the only values a setting may take (e.g. the MPU-9250's ranges). ``param`` is the MAVLink
    parameter name (None: config file only). ``values`` numbers an enumeration for its INT32
    parameter: number -> label, where a string setting's value is the label itself (matched
    without regard to case, after dropping ``prefix``) and a boolean's is 0/1. ``label`` is a
    short description for ground stations when the docstring's first sentence is too long;
    ``group`` overrides the parameter group of the settings section; ``decimals`` how many
    decimals a ground station shows; ``refused`` says why numbers left out of ``values`` are
    refused (``bridge.parameter_table.ParameterSpec.refused``).
    """

    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    param: str | None = None
    values: Mapping[int, str] | None = None
    allowed: tuple[object, ...] | None = None
    label: str = ""
    group: str = ""
    decimals: int | None = None
    prefix: str = ""
    refused: Mapping[int, str] | None = None

    def label_number(self, value: str) -> int | None:
        """The enumeration number of a string setting's value (None: not one of its labels)."""
        if not self.values:
            return None
        key = value.strip().upper()
        if self.prefix:
            key = key.removeprefix(self.prefix.upper())
        if key.isdigit() and int(key) in self.values:
            return int(key)
        for number, label in self.values.items():
            if label.upper() == key:
                return number
        return None


def setting(
    default: T,
    *,
    unit: str = "",
    minimum: float | None = None,
    maximum: float | None = None,
    param: str | None = None,
    values: Mapping[int, str] | None = None,
    allowed: tuple[object, ...] | None = None,
    label: str = "",
    group: str = "",
    decimals: int | None = None,
    prefix: str = "",
    refused: Mapping[int, str] | None = None,
) -> T:
    """A dataclass field with ``default`` and its ``SettingMeta`` (typed as the default, like
    ``dataclasses.field``, so the class reads as before)."""
    meta = SettingMeta(
        unit=unit,
        minimum=minimum,
        maximum=maximum,
        param=param,
        values=values,
        allowed=allowed,
        label=label,
        group=group,
        decimals=decimals,
        prefix=prefix,
        refused=refused,
    )
    return dataclasses.field(default=default, metadata={META_KEY: meta})


def meta_of(f: dataclasses.Field[Any]) -> SettingMeta | None:
    """The ``SettingMeta`` a field was declared with, or None."""
    meta = f.metadata.get(META_KEY)
    return meta if isinstance(meta, SettingMeta) else None


@functools.cache
def field_docs(cls: type) -> Mapping[str, str]:
    """Each field's attribute docstring (the string literal right after it in the class body),
    whitespace normalised, paragraphs kept; read once per class with ``ast``."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):  # no source (a frozen build): no descriptions
        return {}
    body = next(
        (n.body for n in ast.parse(source).body if isinstance(n, ast.ClassDef)),
        [],
    )
    docs: dict[str, str] = {}
    for node, after in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = _normalise(after.value.value)
    return docs


def _normalise(doc: str) -> str:
    paragraphs = re.split(r"\n\s*\n", inspect.cleandoc(doc))
    return "\n\n".join(" ".join(p.split()) for p in paragraphs)


_SENTENCE_END = re.compile(r"(?<=[.!?])\s+(?=[A-Z\"'(`])")


def first_sentence(text: str) -> str:
    """The first sentence of a description (up to the first full stop before a capital)."""
    first = text.split("\n\n", 1)[0]
    return _SENTENCE_END.split(first, 1)[0].strip()
