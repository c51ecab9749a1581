"""recorder_node end to end: real node processes, messages counted in the bag.

Each test starts the installed recorder and a publisher process, and always kills both (by
pid) even when an assertion fails.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import bag_info, open_bag, read_series

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
RECORDER = REPO / "install" / "piezo_ros" / "lib" / "piezo_ros" / "recorder_node"

PUBLISHER = r"""
import json, sys, time
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String
from sensor_msgs.msg import JointState

plan = json.loads(sys.argv[1])
rclpy.init()
node = rclpy.create_node(plan.get("name", "test_pub"))
qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)
TYPES = {"Float64": Float64, "String": String, "JointState": JointState}


def wait_matched(pubs, timeout=20.0):
    end = time.monotonic() + timeout
    while any(p.get_subscription_count() < 1 for p in pubs):
        if time.monotonic() > end:
            print("no subscriber", flush=True)
            sys.exit(3)
        time.sleep(0.02)
    time.sleep(0.3)


best_effort = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
for phase in plan["phases"]:
    lossy = set(phase.get("best_effort", []))
    pubs = [node.create_publisher(TYPES[t], topic, best_effort if topic in lossy else qos)
            for topic, t in phase["topics"]]
    end = time.monotonic() + 30.0
    for topic, n_types in phase.get("wait_types", {}).items():  # other publishers' types seen
        while len(dict(node.get_topic_names_and_types()).get(topic, [])) < n_types:
            if time.monotonic() > end:
                print(f"{topic}: never saw {n_types} types", flush=True)
                sys.exit(4)
            time.sleep(0.05)
    wait_for = phase.get("wait_for", [topic for topic, _ in phase["topics"]])
    wait_matched([p for p, (topic, _) in zip(pubs, phase["topics"]) if topic in wait_for])
    n, rate = phase["count"], phase["rate"]
    t0 = time.perf_counter()
    for k in range(n):
        for pub, (topic, t) in zip(pubs, phase["topics"]):
            msg = TYPES[t]()
            if t == "Float64":
                msg.data = float(k)
            elif t == "String":
                msg.data = str(k)
            else:
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
                msg.position = [1e-6 * k]
            pub.publish(msg)
        while time.perf_counter() < t0 + (k + 1) / rate:
            pass
    print(f"sent {n} x {len(pubs)} in {time.perf_counter() - t0:.3f} s", flush=True)
    time.sleep(phase.get("linger", 0.0))
time.sleep(plan.get("linger", 1.0))
node.destroy_node()
rclpy.shutdown()
"""


@contextmanager
def processes():
    """Popen factory whose processes are all killed (by pid) on exit, even on failure."""
    started: list[subprocess.Popen] = []

    def start(args: list[str], log: Path) -> subprocess.Popen:
        fh = log.open("w")
        proc = subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, env=os.environ.copy())
        fh.close()
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in started:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)


def _publisher(tmp_path: Path, plan: dict) -> list[str]:
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    return [sys.executable, str(script), json.dumps(plan)]


def _recorder(out: Path, *params: str) -> list[str]:
    args = [str(RECORDER), "--ros-args", "-p", f"output:={out}"]
    for p in params:
        args += ["-p", p]
    return args


def _wait(proc: subprocess.Popen, timeout: float) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"process {proc.args[:2]} did not finish in {timeout} s")


def test_records_every_message_at_kilohertz_and_closes_on_sigint(tmp_path: Path) -> None:
    """4 kHz over two topics, then a topic that appears later: every message in the bag.

    Default topics: /stage/*, /gripper/*, /clock; /other/* is not recorded. SIGINT closes the
    bag: metadata.yaml counts equal what is stored, and the counts are logged.
    """
    n, late_n = 4000, 300
    bag = tmp_path / "run"
    plan = {"phases": [
        {"topics": [["/stage/command", "Float64"], ["/stage/joint_states", "JointState"],
                    ["/other/chatter", "String"]], "count": n, "rate": 2000.0,
         "wait_for": ["/stage/command", "/stage/joint_states"]},
        {"topics": [["/gripper/force_debug", "Float64"]], "count": late_n, "rate": 1000.0},
    ]}  # fmt: skip
    with processes() as start:
        rec = start(_recorder(bag), tmp_path / "recorder.log")
        pub = start(_publisher(tmp_path, plan), tmp_path / "publisher.log")
        assert _wait(pub, 60) == 0, (tmp_path / "publisher.log").read_text()
        time.sleep(0.5)
        rec.send_signal(signal.SIGINT)
        assert _wait(rec, 20) == 0
    log = (tmp_path / "recorder.log").read_text()
    info = bag_info(bag)
    assert info.complete, info.problems
    counts = {t.name: t.count for t in info.topics}
    # (Only our topics: another suite's /clock on a colliding domain must not fail this test.)
    assert counts["/stage/command"] == n
    assert counts["/stage/joint_states"] == n
    assert counts["/gripper/force_debug"] == late_n
    assert "/other/chatter" not in counts
    assert all(t.metadata_count == t.count for t in info.topics)
    assert info.version == 9
    assert info.storage_id == "mcap"
    out = read_series(bag, ["/stage/command", "/stage/joint_states.position[0]"])
    np.testing.assert_array_equal(out["/stage/command"].values, np.arange(n, dtype=float))
    js = out["/stage/joint_states.position[0]"]
    np.testing.assert_allclose(js.t, np.arange(n) * 1e-3, atol=1e-9)  # header stamps k ms
    assert f"/stage/command: {n}" in log and "closed" in log
    topics = open_bag(bag).topics()
    assert "reliability: reliable" in topics["/stage/command"].qos


def test_sigterm_closes_sqlite3_bag_and_a_type_mismatch_is_logged(tmp_path: Path) -> None:
    """Explicit topics, SQLite3; two processes advertise /stage/mixed with different types;
    /stage/lossy is published best effort."""
    n = 1500
    bag = tmp_path / "mixed"
    plan_a = {"name": "pub_a", "phases": [
        {"topics": [["/stage/command", "Float64"], ["/stage/mixed", "Float64"],
                    ["/stage/lossy", "Float64"]],
         "best_effort": ["/stage/lossy"], "wait_types": {"/stage/mixed": 2},
         "count": n, "rate": 1500.0}], "linger": 1.5}  # fmt: skip
    # pub_b advertises the second type only once the recorder records the first (its ready
    # topic is up): which type the recorder keeps is then not a race between the two processes
    plan_b = {"name": "pub_b", "phases": [
        {"topics": [], "wait_types": {"/recorder/ready": 1}, "count": 0, "rate": 1.0},
        {"topics": [["/stage/mixed", "String"]], "count": 0, "rate": 1.0, "wait_for": []}],
        "linger": 30.0}  # fmt: skip
    with processes() as start:
        rec = start(
            _recorder(
                bag,
                "storage:=sqlite3",
                "topics:=['/stage/command', '/stage/mixed', '/stage/lossy']",
            ),
            tmp_path / "recorder.log",
        )
        pub_a = start(_publisher(tmp_path, plan_a), tmp_path / "a.log")
        start(_publisher(tmp_path, plan_b), tmp_path / "b.log")  # killed on exit
        assert _wait(pub_a, 60) == 0, (tmp_path / "a.log").read_text()
        rec.send_signal(signal.SIGTERM)
        assert _wait(rec, 20) == 0
    log = (tmp_path / "recorder.log").read_text()
    assert "type mismatch on /stage/mixed" in log
    info = bag_info(bag)
    assert info.complete, info.problems
    assert info.storage_id == "sqlite3"
    counts = {t.name: t.count for t in info.topics}
    assert counts["/stage/command"] == n
    # A best-effort publisher is matched with a best-effort subscription (a reliable one would
    # receive nothing); best effort may drop a few on a loaded machine.
    assert counts["/stage/lossy"] >= 0.9 * n
    topics = open_bag(bag).topics()
    assert "reliability: best_effort" in topics["/stage/lossy"].qos
    assert "best effort" in log


def test_sigkill_leaves_everything_flushed_readable(tmp_path: Path) -> None:
    """After SIGKILL (no metadata.yaml, no MCAP footer) every message flushed is readable.

    The kill comes > max_flush_interval after the last message, so that is all of them.
    """
    n = 1500
    bag = tmp_path / "killed"
    plan = {
        "phases": [{"topics": [["/stage/command", "Float64"]], "count": n, "rate": 1500.0}],
        "linger": 0.2,
    }
    with processes() as start:
        rec = start(_recorder(bag, "max_flush_interval:=0.3"), tmp_path / "recorder.log")
        pub = start(_publisher(tmp_path, plan), tmp_path / "publisher.log")
        assert _wait(pub, 60) == 0, (tmp_path / "publisher.log").read_text()
        time.sleep(1.0)
        rec.send_signal(signal.SIGKILL)
        _wait(rec, 20)
    assert not (bag / "metadata.yaml").exists()
    out = read_series(bag, ["/stage/command"], allow_partial=True)
    np.testing.assert_array_equal(out["/stage/command"].values, np.arange(n, dtype=float))
    info = bag_info(bag)
    assert any("not closed" in p for p in info.problems)
