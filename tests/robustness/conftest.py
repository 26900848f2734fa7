"""Fixtures of the robustness tests."""
import pytest

from robustkit import run_cli


@pytest.fixture
def cli(capsys):
    return lambda *argv: run_cli(capsys, *argv)
