"""MAVLink 2 signing through the command line: ``imu-bridge run --sim --signing-key FILE``, and
``imu-bridge param`` with and without the same key, as a user would type them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from bridge_harness import REPO, cli_bridge, free_udp_port

PASSPHRASE = "end-to-end-signing"


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(PASSPHRASE + "\n")
    path.chmod(0o600)
    return path


def _param(port: int, *args: str, timeout_s: float = 15.0) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable,
        "-m",
        "bridge.cli",
        "param",
        *args,
        "--connect",
        f"udpin:127.0.0.1:{port}",
    ]
    return subprocess.run(
        cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout_s + 30, check=False
    )


def test_a_signed_bridge_takes_writes_only_from_the_key_holder(
    tmp_path: Path, key_file: Path
) -> None:
    port = free_udp_port()
    with cli_bridge(tmp_path, port, "--signing-key", str(key_file)):
        # Reading works for anyone: telemetry and parameter reads are not protected.
        read = _param(port, "get", "SR_ATT_HZ", "--timeout", "15")
        assert read.returncode == 0, read.stderr
        assert float(read.stdout.split()[-1]) == 50.0
        refused = _param(port, "set", "SR_ATT_HZ", "20", "--timeout", "4", timeout_s=4)
        assert refused.returncode != 0
        assert "Refused unsigned PARAM_SET: signing is on" in refused.stdout + refused.stderr
        signed = _param(
            port, "set", "SR_ATT_HZ", "20", "--timeout", "15", "--signing-key", str(key_file)
        )
        assert signed.returncode == 0, signed.stdout + signed.stderr
        check = _param(port, "get", "SR_ATT_HZ", "--timeout", "15")
        assert float(check.stdout.split()[-1]) == 20.0


def test_a_key_file_others_can_read_stops_the_bridge_before_it_starts(
    tmp_path: Path, key_file: Path
) -> None:
    key_file.chmod(0o640)
    cmd = [
        sys.executable,
        "-m",
        "bridge.cli",
        "run",
        "--sim",
        "--duration",
        "1",
        "--signing-key",
        str(key_file),
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and f"chmod 600 {key_file}" in proc.stderr
