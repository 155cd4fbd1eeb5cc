"""Regression suite options: goldens are regenerated only on an explicit request.

``pytest tests/regression --update-goldens`` (or ``CDC_SIL_UPDATE_GOLDENS=1 pytest ...`` from
anywhere) re-records the regression log and rewrites the golden files beside it; review the
diff before committing it.
"""

from __future__ import annotations

import os

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-goldens", action="store_true", default=False,
                     help="re-record tests/regression/data and rewrite its golden files")


@pytest.fixture(scope="session")
def update_goldens(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--update-goldens")) or os.environ.get("CDC_SIL_UPDATE_GOLDENS") == "1"
