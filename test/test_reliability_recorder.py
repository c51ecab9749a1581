"""The recorder killed while the graph runs: SIGKILL loses at most one flush interval,
Ctrl-C closes the bag with complete metadata.

One `piezo-ros launch` of the stage graph (lock-step, 2 kHz, ``max_samples`` = 2.5 s) with two
recorders on the same topics: ``rec_kill`` gets SIGKILL in the middle of the run, ``rec_int``
records to the end and is stopped by the launcher's SIGINT.  Checks:

* the SIGINT bag is complete: metadata.yaml counts equal the stored messages, every plant sample
  k T from its first one to the last is there exactly once (joint_states, command,
  controller_state);
* the SIGKILL bag has no metadata, reading it strictly raises PartialReadError (whose ``partial``
  holds the data), ``allow_partial`` reads it; it holds exactly the first messages of the SIGINT
  bag (a prefix, values equal), and it lacks nothing that reached the other recorder more than
  ``max_flush_interval`` (+ slack) before the kill.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import (
    STAGE_PLANT_PARAMS,
    STAGE_READY,
    Launcher,
    alive,
    harness,
    kill_safe_transport,
    status_values,
)

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module", autouse=True)
def _kill_safe_transport():
    """This file SIGKILLs a recorder: UDPv4 only (nodes_support.KILL_SAFE_TRANSPORT says why).

    No node waits on a recorder once the run started (``~/ready`` is read before sample 0
    only; a reliable KEEP_LAST writer never waits for a dead reader's acknowledgement): a plant
    stalled after the kill is the shared-memory transport's defect, which this file does not
    measure."""
    with kill_safe_transport():
        yield


NS = "rel_rec"
N = 5000  # plant samples (2.5 s at 2 kHz)
FLUSH = 1.0  # [s] the recorder's default max_flush_interval
SLACK = 0.5  # [s] scheduling slack of a loaded machine
TOPICS = [f"/{NS}/joint_states", f"/{NS}/command", f"/{NS}/controller_state", f"/{NS}/reference"]


def _bringup(tmp: Path) -> Path:
    text = (
        (CONFIG / "bringup_stage.yaml").read_text().replace("namespace: stage", f"namespace: {NS}")
    )
    assert STAGE_PLANT_PARAMS in text
    text = text.replace(
        STAGE_PLANT_PARAMS,
        f"parameters: {{max_samples: {N}, status_period: 0.1, "
        "wait_for_nodes: [controller_node, reference_node, rec_kill, rec_int], "
        f"wait_for_topics: [reference], wait_for_publishers: [rec_kill/ready, rec_int/ready, "
        f"{STAGE_READY}]}}",
    )
    text = text.replace(
        "    required: true\n", ""
    )  # the plant ends at max_samples; keep the rest up
    for name in ("rec_kill", "rec_int"):
        text += (
            f"  - executable: recorder_node\n    name: {name}\n"
            f"    parameters: {{output: {tmp / name}, discovery_period: 0.1, "
            f"max_flush_interval: {FLUSH}, topics: [{', '.join(TOPICS)}]}}\n"
        )
    path = tmp / "bringup_rel_rec.yaml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from diagnostic_msgs.msg import DiagnosticArray

    from piezo_ros.nodes.qos import STATUS_QOS

    tmp = tmp_path_factory.mktemp("rel_rec")
    rec: dict[str, Any] = {"tmp": tmp}
    la = Launcher(_bringup(tmp))
    try:
        with harness("observer", f"/{NS}") as h:
            plant: list[dict[str, str]] = []
            h.node.create_subscription(
                DiagnosticArray,
                "plant_status",
                lambda m: plant.append(status_values(m)),
                STATUS_QOS,
            )
            assert h.spin_until(lambda: plant and int(plant[-1]["sample"]) >= N // 2, 90.0), (
                "\n".join(la.lines[-30:])
            )
            pid = int(la.wait_for(r"\[launch\] started .*rec_kill \(pid (\d+)\)", 1).group(1))
            rec["kill_wall_ns"] = time.time_ns()
            os.kill(pid, signal.SIGKILL)
            la.wait_for(r"rec_kill .* crashed: killed by SIGKILL", 10)
            assert h.spin_until(lambda: plant[-1]["done"] == "true", 90.0), (
                plant[-1],
                "\n".join(la.lines[-30:]),
            )
            rec["plant"] = dict(plant[-1])
            h.spin_for(1.0)  # the last samples reach the recorder
        la.proc.send_signal(signal.SIGINT)
        try:
            rec["launch_exit"] = la.proc.wait(40)
        except subprocess.TimeoutExpired:
            pytest.fail(
                "the launcher did not stop within 40 s of SIGINT:\n" + "\n".join(la.lines[-40:])
            )
        rec["lines"] = list(la.lines)
        rec["alive"] = [p for p in la.child_pids() if alive(p)]
    finally:
        la.close()
    return rec


def _stamps(
    bag: Path, topic: str, partial: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from piezo_ros.bag import read_series

    sel = {
        f"/{NS}/joint_states": ".position[0]",
        f"/{NS}/command": ".data",
        f"/{NS}/controller_state": ".command",
        f"/{NS}/reference": ".position[0]",
    }[topic]
    s = read_series(bag, [topic + sel], allow_partial=partial)[topic + sel]
    return (
        np.round(s.t * 1e9).astype(np.int64),
        np.asarray(s.values),
        np.round(s.t_log * 1e9).astype(np.int64),
    )


def test_sigint_closes_the_bag_with_complete_metadata(run) -> None:
    from piezo_ros.bag import bag_info

    bag = run["tmp"] / "rec_int"
    assert (bag / "metadata.yaml").exists()
    info = bag_info(bag)
    assert info.complete, info.problems
    counts = {t.name: (t.count, t.metadata_count) for t in info.topics}
    assert all(c == m for c, m in counts.values()), counts
    assert "closed" in "\n".join(ln for ln in run["lines"] if "rec_int" in ln)
    assert run["launch_exit"] == 1 and run["alive"] == []  # 1: rec_kill crashed


def test_sigint_bag_has_every_sample_once(run) -> None:
    bag = run["tmp"] / "rec_int"
    assert int(run["plant"]["sample"]) == N - 1
    js, _, _ = _stamps(bag, f"/{NS}/joint_states")
    k = js // 500_000
    assert np.all(js == k * 500_000)  # on the 0.5 ms grid
    assert np.array_equal(k, np.arange(k[0], N)), (k[0], len(k))  # gap-free to the last sample
    assert k[0] == 0, k[0]  # the plant waited for the recorder's ready
    cs, _, _ = _stamps(bag, f"/{NS}/controller_state")
    assert set(js.tolist()) <= set(cs.tolist())  # one controller sample per plant sample
    cmd, _, _ = _stamps(bag, f"/{NS}/command")
    assert len(np.unique(cmd)) == len(cmd)  # one command per sample...
    assert set(js[js >= cmd[0]].tolist()) <= set(cmd.tolist())  # ...for each plant sample


def test_sigkill_bag_is_readable_and_a_prefix_of_the_complete_one(run) -> None:
    from piezo_ros.bag import PartialReadError, read_series

    killed, full = run["tmp"] / "rec_kill", run["tmp"] / "rec_int"
    assert not (killed / "metadata.yaml").exists()
    with pytest.raises(PartialReadError) as info:
        read_series(killed, [f"/{NS}/joint_states.position[0]"])
    assert len(info.value.partial[f"/{NS}/joint_states.position[0]"].t) > 0
    kill_ns = run["kill_wall_ns"]
    for topic in (f"/{NS}/joint_states", f"/{NS}/command", f"/{NS}/controller_state"):
        ks, kv, _ = _stamps(killed, topic, partial=True)
        fs, fv, flog = _stamps(full, topic)
        assert len(ks) > 0, topic
        # where the killed recording starts inside the complete one, by stamp (commands carry the
        # stamp of the sample they answer)
        start = max(ks[0], fs[0])
        i0, j0 = int(np.searchsorted(fs, start)), int(np.searchsorted(ks, start))
        kv_ = kv[j0:]
        # the killed bag is a prefix of the complete one: the same values in the same order
        np.testing.assert_array_equal(kv_, fv[i0 : i0 + len(kv_)], err_msg=topic)
        # and it lacks nothing that arrived more than one flush interval before the kill
        due = int(np.sum(flog[i0:] <= kill_ns - int((FLUSH + SLACK) * 1e9)))
        assert len(kv_) >= due, (topic, len(kv_), due)
        assert len(kv_) < len(fv) - i0  # the kill did cut it short
