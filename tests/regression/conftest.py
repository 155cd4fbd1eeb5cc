"""Regression suite options: goldens are regenerated only on an explicit request.

``pytest --update-goldens`` (or ``CDC_SIL_UPDATE_GOLDENS=1 pytest ...`` from
anywhere) rewrites the golden files in ``data/`` from a fresh recording; review the diff
before committing it.
"""

from __future__ import annotations

import os

import pytest


# --update-goldens itself is declared in tests/conftest.py so that it works from the repo root.


@pytest.fixture(scope="session")
def update_goldens(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--update-goldens")) or os.environ.get("CDC_SIL_UPDATE_GOLDENS") == "1"
