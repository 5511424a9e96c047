"""Fixtures for the protocol tests: one codec and the cantools database, shared by the session."""

from __future__ import annotations

import cantools
import pytest

from protocol.codec import Codec
from protocol.dbc import load_database


@pytest.fixture(scope="session")
def codec() -> Codec:
    return Codec()


@pytest.fixture(scope="session")
def db() -> cantools.database.can.Database:
    return load_database()
