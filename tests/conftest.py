"""Options for the whole suite (so they work from the repo root as well as per folder)."""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-goldens", action="store_true", default=False,
                     help="re-record tests/regression/data and rewrite its golden files")
