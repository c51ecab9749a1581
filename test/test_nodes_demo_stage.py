"""demo_stage: the plant node over DDS with the book's 0.5 Hz, 0-10 V sine (Fig. 4.2)."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros


def test_demo_loop_width_equals_simulate_and_the_book(capsys):
    """One period: node samples == simulate (0 nm apart), h/H within 1 % of the book's 14.4 %."""
    from piezo_ros.demo_stage import BOOK_LOOP_WIDTH, main, run_demo

    r = run_demo("ch4_stage", periods=1, seed=0)
    assert r["max_abs_diff_m"] == 0.0
    assert r["loop_width"] == r["loop_width_offline"]
    assert abs(r["loop_width"] - BOOK_LOOP_WIDTH) < 0.01
    assert main(["--periods", "0"]) == 2
    assert "--periods must be >= 1" in capsys.readouterr().err
