"""Shared fixtures: a seeded rng, a per-module ROS domain, paths."""

from __future__ import annotations

import os
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: needs rclpy and DDS (runs in make test)")
    config.addinivalue_line("markers", "slow: takes more than a few seconds")


def run_code(code: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``python -c code`` in a fresh interpreter from the repo root, output collected."""
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: tests are reproducible."""
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="module")
def _ros_domain(request: pytest.FixtureRequest):
    """Give each test module its own ROS_DOMAIN_ID so DDS traffic never crosses tests.

    The process id is mixed in: another checkout may run the same modules on this machine at the
    same time (a clean-clone check, CI), and the same domain would let its graph inject messages
    into ours.  1..100 only: ROS 2 documents 0..101 as the domains whose DDS ports stay below
    Linux's ephemeral port range (32768+), where a port can already be taken.
    """
    old = os.environ.get("ROS_DOMAIN_ID")
    domain = 1 + (zlib.crc32(request.module.__name__.encode()) + os.getpid()) % 100
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    yield
    if old is None:
        os.environ.pop("ROS_DOMAIN_ID", None)
    else:
        os.environ["ROS_DOMAIN_ID"] = old
