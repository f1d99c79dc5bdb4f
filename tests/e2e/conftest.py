"""Fixtures of the end-to-end tier."""

from pathlib import Path

import pytest
from click.testing import CliRunner

from hypermpc.cli import main

TOY = f"{Path(__file__).resolve().parent.parent / 'toy_system.py'}:TOY"


@pytest.fixture(scope="session")
def toy_experiment(tmp_path_factory):
    """The toy's tiny experiment (``reproduce TOY --preset tiny``), run once for the tier's
    tests; they read it, copy it or run it again with `--reuse-runs` (the same numbers)."""
    out = tmp_path_factory.mktemp("engine") / "toy"
    result = CliRunner().invoke(main, ["reproduce", TOY, "--preset", "tiny", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out
