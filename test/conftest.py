"""Shared fixtures for the vs6577 test suite."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
# CI and developer machines have the project's shared/ folder beside the repository.
SHARED_REFERENCE = REPO.parent / "shared" / "reference" / "fk_vectors.json"


@pytest.fixture(scope="session")
def fk_vectors() -> list[dict]:
    return json.loads((DATA / "fk_vectors.json").read_text())["vectors"]


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
