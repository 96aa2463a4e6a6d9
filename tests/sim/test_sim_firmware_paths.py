"""Finding the firmware and its simulation harness wherever the bridge runs from, and building
the sources that ship with the package out of tree, into the cache folder."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from bridge.cli import main
from bridge.sim import firmware_build
from bridge.sim.firmware_build import ENV_REPO, FirmwarePaths, firmware_paths
from bridge.sources.base import SourceError

REPO = Path(__file__).resolve().parents[2]


def make_checkout(root: Path) -> Path:
    """A folder that looks like an imu-bridge checkout (both Makefiles)."""
    (root / "firmware" / "sim").mkdir(parents=True)
    (root / "firmware" / "Makefile").write_text("all:\n")
    (root / "firmware" / "sim" / "Makefile").write_text("all:\n")
    return root


@pytest.fixture
def installed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The package as a wheel installs it: no checkout around it, the firmware sources in
    bridge/firmware_src, and a cache folder of its own; run from an unrelated folder."""
    site = tmp_path / "site-packages"
    packaged = site / "bridge" / "firmware_src"
    shutil.copytree(
        REPO / "firmware", packaged, ignore=shutil.ignore_patterns("build", "*.o", "*.d")
    )
    monkeypatch.setattr(firmware_build, "PACKAGE_ROOT", site)
    monkeypatch.setattr(firmware_build, "PACKAGED_SOURCES", packaged)
    monkeypatch.setattr(firmware_build, "cache_dir", lambda: tmp_path / "cache" / "firmware-x")
    monkeypatch.delenv(ENV_REPO, raising=False)
    elsewhere = tmp_path / "home"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    return packaged


def test_a_checkout_builds_in_place(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_REPO, raising=False)
    paths = firmware_paths()
    assert paths.source == REPO / "firmware"
    assert paths.firmware_elf == REPO / "firmware" / "build" / "imu_bridge.elf"
    assert paths.harness == REPO / "firmware" / "sim" / "build" / "imu_sim"
    assert paths.in_place
    assert paths.make_commands() == [
        ["make", "-C", str(REPO / "firmware")],
        ["make", "-C", str(REPO / "firmware" / "sim")],
    ]


def test_the_environment_or_argument_names_a_checkout(tmp_path, monkeypatch) -> None:
    checkout = make_checkout(tmp_path / "clone")
    monkeypatch.setenv(ENV_REPO, str(checkout))
    assert firmware_paths().source == checkout / "firmware"
    other = make_checkout(tmp_path / "other")
    assert firmware_paths(other).source == other / "firmware"  # the argument wins
    with pytest.raises(SourceError, match=f"not an imu-bridge checkout.*{ENV_REPO}"):
        firmware_paths(tmp_path / "nothing-here")


def test_an_installed_package_uses_its_sources_and_the_cache(installed: Path, tmp_path) -> None:
    paths = firmware_paths()
    assert paths.origin == "the package"
    assert paths.source == installed
    assert paths.build == tmp_path / "cache" / "firmware-x" / "firmware"
    assert not paths.in_place
    assert paths.make_commands()[0] == ["make", "-C", str(installed), f"BUILD={paths.build}"]
    hint = paths.build_hint()
    assert "imu-bridge firmware build" in hint and f"BUILD={paths.sim_build}" in hint


def test_a_checkout_around_the_current_folder_wins_over_the_package(
    installed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    checkout = make_checkout(tmp_path / "clone")
    (checkout / "bench").mkdir()
    monkeypatch.chdir(checkout / "bench")
    assert firmware_paths().source == checkout / "firmware"


def test_running_unbuilt_says_exactly_what_to_run(installed: Path, capsys) -> None:
    assert main(["run", "--sim", "firmware", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert "imu_sim" in err and "imu_bridge.elf" in err
    assert "not built" in err and "imu-bridge firmware build" in err
    assert main(["firmware", "where"]) == 0
    out = capsys.readouterr().out
    assert "firmware from the package (not built)" in out
    assert str(installed) in out


def test_the_packaged_sources_build_out_of_tree(installed: Path, capsys) -> None:
    """The real toolchain: a plain install builds its firmware and harness in the cache."""
    problem = firmware_build.toolchain_problem()
    if problem:
        if os.environ.get("CI"):
            pytest.fail(f"CI must be able to build the firmware: {problem}")
        pytest.skip(problem)
    assert main(["firmware", "build"]) == 0
    out = capsys.readouterr().out
    paths: FirmwarePaths = firmware_paths()
    assert paths.missing() == []
    assert "Program:" in out and "ready: imu-bridge run --sim firmware" in out
    # site-packages may be read-only: nothing is written there.
    assert not (installed / "build").exists() and not (installed / "sim" / "build").exists()
