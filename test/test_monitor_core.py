"""The monitor core on data made by independent code (scipy's ZOH and lfilter, not the physics
core): a gain step at a known time, a clean run, threshold hysteresis, pairing, the fit."""

from __future__ import annotations

import numpy as np
import pytest
from monitor_support import NOISE, T
from monitor_support import command as _command
from monitor_support import desc as _desc
from monitor_support import stage as _stage

from piezo_ros.monitor import OK, WARN, ModelMonitor, MonitorSettings, run_fit
from piezo_ros.monitor.pairing import SamplePairer


def test_gain_step_warns_after_the_onset_and_not_before(rng: np.random.Generator) -> None:
    n, t0 = int(6.0 / T), 3.0
    t = np.arange(n) * T
    u = _command(n, rng)
    y = _stage(u, np.where(t >= t0, 1.004, 1.0), rng)  # ~14x the noise RMS
    mon = ModelMonitor(_desc())
    windows = mon.feed(u, y)
    before = [w for w in windows if w.t_end < t0]
    after = [w for w in windows if w.t_end > t0 + 0.5]
    assert before and all(w.level == OK for w in before)
    assert after and all(w.level >= WARN for w in after)  # WARN or ERROR
    first = next(w for w in windows if w.level != OK)
    assert t0 < first.t_end < t0 + 0.3
    # the change point: the onset estimate lands on the step, not on a window start
    assert abs(mon.onset_sample * T - t0) < 0.01
    # the floor stays at the noise (it is never updated with the effect in the error)
    assert after[-1].noise_floor == pytest.approx(NOISE, rel=0.25)


def test_clean_run_never_warns_and_its_floor_is_the_noise(rng: np.random.Generator) -> None:
    n = int(30.0 / T)
    u = _command(n, rng)
    y = _stage(u, np.ones(n), rng)
    windows = ModelMonitor(_desc()).feed(u, y)
    assert len(windows) > 500
    assert all(w.level == OK for w in windows)
    ratios = np.array([w.ratio for w in windows])
    assert np.median(ratios) == pytest.approx(1.0, abs=0.2)
    assert np.median([w.noise_floor for w in windows]) == pytest.approx(NOISE, rel=0.2)


def test_thresholds_have_hysteresis(rng: np.random.Generator) -> None:
    """An error between the off and on ratios never enters WARN, but does not leave it.

    The error is a measurement offset (a ratio that does not swing with the command):
    2.5x the noise gives a ratio of sqrt(1 + 2.5^2) = 2.7, between warn_off 1.5 and warn_on 4.
    """
    s = MonitorSettings(warn_on=4.0, warn_off=1.5, error_on=200.0, error_off=150.0)
    n = int(8.0 / T)
    t = np.arange(n) * T
    u = _command(n, rng)
    y = _stage(u, np.ones(n), rng)
    mid = 2.5 * NOISE
    alone = ModelMonitor(_desc(), s).feed(u, y + np.where(t >= 2.0, mid, 0.0))
    assert all(w.level == OK for w in alone)
    offset = np.where(t >= 2.0, 10 * NOISE, 0.0)
    offset = np.where(t >= 3.0, mid, offset)
    offset = np.where(t >= 6.0, 0.0, offset)
    windows = ModelMonitor(_desc(), s).feed(u, y + offset)
    level = {round(w.t_end, 3): w.level for w in windows}
    assert level[2.5] == WARN
    assert all(lv == WARN for tt, lv in level.items() if 3.5 <= tt <= 5.9)
    assert all(lv == OK for tt, lv in level.items() if tt >= 6.5)


def test_same_samples_give_the_same_windows_and_requests(rng: np.random.Generator) -> None:
    n, t0 = int(4.0 / T), 2.0
    t = np.arange(n) * T
    u = _command(n, rng)
    y = _stage(u, np.where(t >= t0, 1.01, 1.0), rng)

    def run() -> tuple[list[object], list[tuple[int, int, int]]]:
        mon = ModelMonitor(_desc())
        reqs = []
        for uk, yk in zip(u, y, strict=True):
            mon.add(uk, yk)
            r = mon.take_fit_request()
            if r is not None:
                reqs.append((r.id, r.start_sample, r.end_sample))
        return mon.windows, reqs

    a, b = run(), run()
    assert a == b and a[1]


def test_non_finite_measurement_is_an_error(rng: np.random.Generator) -> None:
    n = int(1.0 / T)
    u = _command(n, rng)
    y = _stage(u, np.ones(n), rng)
    y[int(0.8 / T)] = np.nan
    windows = ModelMonitor(_desc()).feed(u, y)
    assert windows[-1].level == 2


def test_fit_names_the_gain_change_and_its_ratio(rng: np.random.Generator) -> None:
    n, t0 = int(4.5 / T), 3.0
    t = np.arange(n) * T
    u = _command(n, rng)
    y = _stage(u, np.where(t >= t0, 1.004, 1.0), rng)
    mon = ModelMonitor(_desc())
    request = None
    for uk, yk in zip(u, y, strict=True):
        mon.add(uk, yk)
        request = mon.take_fit_request() or request
    assert request is not None
    res = run_fit(request, _desc())
    assert res.effect == "gain_mismatch"
    assert res.params["gain_ratio"] == pytest.approx(1.004, abs=4e-4)
    again = run_fit(request, _desc())
    assert again.key() == res.key()


def test_pairing_by_stamp_does_not_depend_on_arrival_order() -> None:
    ys = [(k, 10.0 + k) for k in range(1, 6)]
    us = [(k, 0.1 * k) for k in range(1, 6)]
    lockstep = SamplePairer()
    a = []
    for (ky, y), (ku, u) in zip(ys, us, strict=True):
        a += lockstep.output(ky, y) + lockstep.command(ku, u)
    shuffled = SamplePairer()
    b = []
    for ku, u in us[:3]:  # commands ahead of their samples
        b += shuffled.command(ku, u)
    for ky, y in ys[:3]:
        b += shuffled.output(ky, y)
    for (ky, y), (ku, u) in zip(ys[3:], us[3:], strict=True):
        b += shuffled.output(ky, y) + shuffled.command(ku, u)
    assert a == b == [(0.1 * k, 10.0 + k) for k in range(1, 6)]


def test_pairing_holds_the_last_command_for_a_sample_whose_command_never_comes() -> None:
    """Commands come in order on their topic: a later one means the earlier will not come."""
    p = SamplePairer(max_pending=3)
    out = p.output(1, 1.0) + p.command(1, 0.5)
    out += p.output(2, 2.0)  # its command never comes
    out += p.output(3, 3.0)  # nothing yet: sample 2's command may still be on its way
    assert out == [(0.5, 1.0)]
    out += p.command(3, 0.9)  # sample 3's command: sample 2 went with the held 0.5
    out += p.command(2, 0.8)  # late after all: only the held value changes
    out += p.output(4, 4.0) + p.command(0, 0.7)  # unstamped: the newest sample
    assert out == [(0.5, 1.0), (0.5, 2.0), (0.9, 3.0), (0.7, 4.0)]
    assert p.stale == 1 and p.held == 0.7
    # a dead controller: after max_pending samples without a command, the held one
    out = [pair for k in range(5, 10) for pair in p.output(k, float(k))]
    assert out == [(0.7, 5.0), (0.7, 6.0)]


def test_pairing_does_not_depend_on_how_the_two_topics_interleave() -> None:
    """Any interleaving that keeps each topic's own order gives the same pairs (sample 0 of a
    sim-time run is stamped 0, as an unstamped command is)."""
    rng = np.random.default_rng(3)
    n = 200
    ys = [("y", k, 10.0 + k) for k in range(n)]
    us = [("u", k, 1.0 + 0.1 * k) for k in range(n) if k % 17 != 5]  # some never come
    want = None
    for _ in range(20):
        picks = rng.permutation([0] * len(ys) + [1] * len(us))
        streams = [iter(ys), iter(us)]
        p = SamplePairer(max_pending=10_000)
        got = []
        for which in picks:
            kind, k, v = next(streams[which])
            got += p.output(k, v) if kind == "y" else p.command(k, v)
        got += p.command(n, 0.0)  # a final command releases the rest
        want = want or got
        assert got == want
    held = 0.0
    expect = []
    for k in range(n):
        held = 1.0 + 0.1 * k if k % 17 != 5 else held
        expect.append((held, 10.0 + k))
    assert want == expect


def test_an_episode_that_ends_before_its_fit_still_gets_one(rng: np.random.Generator) -> None:
    """A short error episode (an effect acting only in one region of the command): the level
    is back at OK before onset + fit_min, and the fit of that episode is still requested."""
    n = int(3.0 / T)
    t = np.arange(n) * T
    u = _command(n, rng)
    y = _stage(u, np.ones(n), rng) + np.where((t >= 1.5) & (t < 1.65), 10 * NOISE, 0.0)
    mon = ModelMonitor(_desc(), MonitorSettings(fit_min=0.6))  # back at OK 0.4 s after
    requests = []
    levels = []
    for uk, yk in zip(u, y, strict=True):
        w = mon.add(uk, yk)
        if w is not None:
            levels.append((w.t_end, w.level))
        r = mon.take_fit_request()
        if r is not None:
            requests.append(r)
    back = [tt for tt, lv in levels if tt > 1.6 and lv == OK]
    assert back and back[0] < 1.5 + mon.settings.fit_min
    assert len(requests) == 1
    assert abs(requests[0].onset_sample * T - 1.5) < 0.01
    assert requests[0].end_sample * T >= 1.5 + mon.settings.fit_min
