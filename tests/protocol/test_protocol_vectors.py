"""The vectors file is what the generator produces, and is shaped as firmware/PROTOCOL.md says."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]
GENERATOR = ROOT / "tools" / "make_protocol_vectors.py"
VECTORS_PATH = ROOT / "firmware" / "protocol-vectors.json"


def load_generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_protocol_vectors", GENERATOR)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_file_is_up_to_date() -> None:
    generator = load_generator()
    assert VECTORS_PATH.read_text(encoding="utf-8") == generator.render(generator.build_vectors())
    assert generator.main(["--check"]) == 0


def test_structure(vectors: dict) -> None:
    assert vectors["protocol_version"] == 1
    assert set(vectors) >= {"crc16", "cobs", "packets", "text_lines", "seq_gaps"}
    names = [p["name"] for p in vectors["packets"]]
    assert len(names) == len(set(names))
    for p in vectors["packets"]:
        assert p["type"] in {"sample", "info", "text", "command", "corrupt"}
        assert ("error" in p) == (p["type"] == "corrupt")
        assert ("fields" in p) == (p["type"] != "corrupt")
        wire = bytes.fromhex(p["wire"])
        assert wire[-1] == 0 and 0 not in wire[:-1]
    for line in vectors["text_lines"]:
        assert ("error" in line) != ("fields" in line)
        assert line["line"].endswith("\n")
