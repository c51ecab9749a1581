"""Shared fixtures: a seeded rng, a per-module ROS domain, paths."""
from __future__ import annotations

import os
import zlib
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
SHARED = REPO.parent / "shared"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: needs rclpy and DDS (runs in make test)")
    config.addinivalue_line("markers", "slow: takes more than a few seconds")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: tests are reproducible."""
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="module")
def _ros_domain(request: pytest.FixtureRequest):
    """Give each test module its own ROS_DOMAIN_ID so DDS traffic never crosses tests."""
    old = os.environ.get("ROS_DOMAIN_ID")
    domain = 1 + zlib.crc32(request.module.__name__.encode()) % 100
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    yield
    if old is None:
        os.environ.pop("ROS_DOMAIN_ID", None)
    else:
        os.environ["ROS_DOMAIN_ID"] = old
