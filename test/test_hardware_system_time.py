"""The nodes over a second StageIO in system time: stage_driver_node + LoopbackIO, as hardware.

stage_driver_node (``io: loopback``, ch4_stage in real time), controller_node (PID, designed for
one sample of latency) and recorder_node run as processes with ``use_sim_time: false`` and no
/clock; the driver publishes its samples with the sensor-data profile (best effort) and the
controller's joint_states reader is set best effort through the standard QoS override
parameter.  Checked against references the nodes did not make: the stamps lie in the test's own
system-time window, each command answers a published sample, the voltage held before sample k is
the command answering sample k - 2 (one period of declared latency on top of the zero-order
hold), and the stage settles on the set-point (integral action: zero steady-state error).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from nodes_support import harness, latency_histogram, node_process

pytestmark = pytest.mark.ros

NS = "/hw_sys"
PRESET = "ch4_stage"
RATE = 500.0  # [Hz] real time on a shared 2-core machine, with margin
SETPOINT = 5.0e-6  # [m]
RUN_S = 6.0  # [s] wall (= stage) time after the loop closed


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    from rclpy.qos import ReliabilityPolicy

    from piezo_msgs.msg import Reference
    from piezo_ros.nodes.qos import SAMPLE_QOS
    from piezo_ros.physics import save_plant
    from piezo_ros.physics.description import plant_from_name
    from piezo_ros.timebase import set_stamp

    tmp = tmp_path_factory.mktemp("hw")
    bag = tmp / "bag"
    # the preset resampled to RATE: driver and controller model share it
    save_plant(plant_from_name(PRESET, RATE), tmp / "plant.yaml")
    plant = str(tmp / "plant.yaml")
    common = {"use_sim_time": False}
    driver = {**common, "io": "loopback", "plant": plant, "seed": 3, "latency_steps": 1,
              "status_period": 0.2}  # fmt: skip
    ctrl = {
        **common,
        "plant": plant,
        "algorithm": "pid",
        "latency_steps": 1,
        f"qos_overrides.{NS}/joint_states.subscription.reliability": "best_effort",
    }
    rec = {**common, "output": str(bag),
           "topics": [f"{NS}/joint_states", f"{NS}/applied_command", f"{NS}/command",
                      f"{NS}/plant_status"]}  # fmt: skip
    out: dict = {"bag": bag}
    with (
        node_process("recorder_node", rec, NS, tmp / "rec.log") as recorder,
        node_process("controller_node", ctrl, NS, tmp / "ctrl.log") as controller,
        node_process("stage_driver_node", driver, NS, tmp / "drv.log") as drv,
        harness("hw_setpoint", NS) as h,
    ):
        pub = h.node.create_publisher(Reference, "reference", SAMPLE_QOS)
        ref = Reference(name=["axis"])
        ref.position = [SETPOINT]

        def wired() -> bool:
            infos = h.node.get_publishers_info_by_topic(f"{NS}/joint_states")
            return (
                bool(infos)
                and h.node.count_subscribers(f"{NS}/joint_states") >= 2
                and pub.get_subscription_count() >= 1  # the controller
                and h.node.count_publishers(f"{NS}/recorder_node/ready") > 0
            )

        assert h.spin_until(wired, 60.0), (drv.text()[-2000:], controller.text()[-2000:])
        out["js_reliability"] = [
            i.qos_profile.reliability
            for i in h.node.get_publishers_info_by_topic(f"{NS}/joint_states")
        ]
        out["clock_publishers"] = h.node.count_publishers("/clock")
        out["best_effort"] = ReliabilityPolicy.BEST_EFFORT
        out["t_start_ns"] = time.time_ns()
        set_stamp(ref.header.stamp, out["t_start_ns"])
        pub.publish(ref)
        deadline = time.monotonic() + RUN_S
        while time.monotonic() < deadline:  # repeated: a set-point lost to a late match is not
            h.spin_for(0.25)
            pub.publish(ref)
        out["t_end_ns"] = time.time_ns()
        out["logs"] = {"driver": drv.text(), "controller": controller.text()}
        drv.stop()
        controller.stop()
        assert recorder.stop() == 0, recorder.text()[-2000:]
    yield out


def _series(bag: Path, topic: str) -> tuple[np.ndarray, list]:
    from piezo_ros.bag import read_messages
    from piezo_ros.timebase import stamp_to_ns

    msgs = list(read_messages(bag, [topic]))
    return np.array([stamp_to_ns(m.msg.header.stamp) for m in msgs], dtype=np.int64), msgs


def _driver_status(run) -> dict[str, str]:
    from nodes_support import status_values

    _, msgs = _series(run["bag"], f"{NS}/plant_status")
    return status_values(msgs[-1].msg)


def _require_realtime(run) -> None:
    """The latency figures need the driver's thread at its rate: when more than 5 % of the
    ticks were missed (overruns) or found their command late, the machine was too loaded for a
    real-time loop and the run says nothing about the latency (skipped, with the figures)."""
    st = _driver_status(run)
    n = int(st["sample"]) + 1
    bad = int(st["overruns"]) + int(st["late_ticks"])
    if bad > 0.05 * n:
        pytest.skip(f"machine too loaded: {st['overruns']} overruns, {st['late_ticks']} late "
                    f"ticks in {n} samples")  # fmt: skip


def test_driver_publishes_best_effort_without_clock(run) -> None:
    assert run["js_reliability"] == [run["best_effort"]]
    assert run["clock_publishers"] == 0


def test_samples_are_stamped_in_system_time_at_the_rate(run) -> None:
    t, _ = _series(run["bag"], f"{NS}/joint_states")
    inside = t[(t >= run["t_start_ns"]) & (t <= run["t_end_ns"])]
    # the samples of the run window, stamped by the system clock (not k T from zero)
    assert inside.size >= 0.8 * RATE * RUN_S, (inside.size, t[:3])
    assert np.all(np.diff(t) > 0)
    period = np.median(np.diff(inside)) * 1e-9
    assert period == pytest.approx(1.0 / RATE, rel=0.05)


def test_commands_answer_samples_with_one_sample_latency(run) -> None:
    """The driver runs free from its start (hardware does not wait for the recorder); over the
    recorded window each command answers a recorded sample, and the voltage held before sample
    k is never a command newer than the one answering k - 2."""
    _require_realtime(run)
    t_js, _ = _series(run["bag"], f"{NS}/joint_states")
    t_cmd, cmds = _series(run["bag"], f"{NS}/command")
    index = {int(s): k for k, s in enumerate(t_js)}
    window = t_cmd >= t_js[0]
    answered = [index.get(int(s)) for s in t_cmd[window]]
    known = [k for k in answered if k is not None]
    # best effort: the recorder may lose a sample on a starved machine, not many
    assert len(known) >= 0.9 * len(answered) and len(known) >= 0.5 * len(t_js)
    command = dict(zip(answered, (m.msg.data for m, w in zip(cmds, window, strict=True) if w),
                       strict=True))  # fmt: skip
    # applied_command: the voltage held over the period before each sample, by the sample's stamp
    t_ap, ap = _series(run["bag"], f"{NS}/applied_command")
    by_stamp = {int(s): m.msg.data for s, m in zip(t_ap, ap, strict=True)}
    effort = [by_stamp.get(int(s)) for s in t_js]
    assert sum(e is not None for e in effort) >= 0.9 * len(effort)
    period = round(1e9 / RATE)

    def contiguous(k: int) -> bool:  # samples k-2, k-1, k all recorded, one period apart
        return all(abs(int(t_js[j] - t_js[j - 1]) - period) < period // 2 for j in (k - 1, k))

    ks = [
        k
        for k in range(2, len(effort))
        if contiguous(k) and k - 2 in command and effort[k] is not None
    ]
    assert len(ks) > 0.2 * len(effort)
    on_time = sum(effort[k] == command[k - 2] for k in ks)
    # a late command is held over (the previous one stays), never one applied early
    older = sum(any(effort[k] == command.get(j) for j in range(k - 20, k - 1)) for k in ks)
    early = sum(effort[k] == command.get(k - 1) != command[k - 2] for k in ks)
    assert on_time >= 0.5 * len(ks), (on_time, len(ks))
    assert older >= 0.95 * len(ks), (older, len(ks))
    assert early == 0


def test_driver_reports_the_latency_it_saw(run) -> None:
    vals = _driver_status(run)
    hist = latency_histogram(vals)
    assert min(hist) >= 1, hist  # never applied before its declared tick
    _require_realtime(run)
    assert vals["mode"] == "hardware" and vals["latency_steps"] == "1"
    assert hist.get(1, 0) >= 0.5 * sum(hist.values()), hist
    assert vals["tripped"] == "false" and vals["clamped"] == "0"


def test_stage_settles_on_the_setpoint(run) -> None:
    t, js = _series(run["bag"], f"{NS}/joint_states")
    x = np.array([m.msg.position[0] for m in js])
    last = x[t >= run["t_end_ns"] - 1_000_000_000]  # the last second
    assert last.size > 0.5 * RATE
    assert abs(np.mean(last) - SETPOINT) < 0.02 * SETPOINT, np.mean(last)
