"""Shared fixtures: the `versatile` command-line binary the CLI-parity tests run."""

import os
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _find_cli():
    explicit = os.environ.get("VERSATILE_CLI")
    if explicit:
        return explicit
    for profile in ("release", "debug"):
        candidate = ROOT / "target" / profile / "versatile"
        if candidate.exists():
            return str(candidate)
    return shutil.which("versatile")


@pytest.fixture(scope="session")
def cli():
    """The CLI binary. Missing, the test fails when VERSATILE_REQUIRE_CLI=1 (CI sets it after
    `cargo test` built it), else it is skipped."""
    path = _find_cli()
    if path is None:
        if os.environ.get("VERSATILE_REQUIRE_CLI") == "1":
            pytest.fail("no versatile binary: build it with `cargo build -p versatile-app` or set VERSATILE_CLI")
        pytest.skip("no versatile binary (cargo build -p versatile-app)")
    return path
