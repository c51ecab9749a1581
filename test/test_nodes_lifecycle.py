"""plant_node and controller_node as managed (lifecycle) nodes, over real processes.

Driven with ``piezo-ros lifecycle NODE get|set TRANSITION`` as a pip-only user types it:
* a plant started with ``autostart: false`` publishes nothing until configured and activated,
  stops on deactivate holding its safe command (applied_command, held_command), resumes
  on activate from that command; /diagnostics names its state; a transition not allowed from
  the current state is refused (exit 1);
* a controller whose configuration is bad stays unconfigured, saying why;
* a running lock-step pair: deactivating the controller makes the plant hold the controller's
  safe command; re-activated, the controller starts from the command the plant holds (its
  latched held_command), so the command does not jump.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from nodes_support import harness, node_process, sample_index

pytestmark = pytest.mark.ros

SAFE_PLANT = 1.5  # [V]
SAFE_CTRL = 0.5  # [V]
RATE = 200.0  # [Hz] the free-running plant of the first test
T_PLANT = 1.0 / RATE


def lifecycle(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "piezo_ros.cli.piezo_ros", "lifecycle", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.fixture(scope="module")
def plant_run(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.diagnostics import DIAGNOSTICS_QOS
    from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

    ns = "/life_plant"
    node = f"{ns}/plant_node"
    params = {
        "mode": "free_running",
        "autostart": False,
        "safe_command": SAFE_PLANT,
        "publish_clock": False,
        "rate": RATE,  # slow enough for this test's reader on a loaded machine
    }
    rec: dict = {"js": [], "ap": [], "diag": [], "held": [], "steps": {}}
    log = tmp_path_factory.mktemp("life") / "plant.log"
    with node_process("plant_node", params, ns, log) as plant, harness("life_obs", ns) as h:
        h.node.create_subscription(JointState, "joint_states", rec["js"].append, SAMPLE_QOS)
        h.node.create_subscription(Command, "applied_command", rec["ap"].append, SAMPLE_QOS)
        h.node.create_subscription(Command, "held_command", rec["held"].append, STATUS_QOS)
        h.node.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: rec["diag"].extend(s for s in m.status if s.name == node),
            DIAGNOSTICS_QOS,
        )
        pub = h.node.create_publisher(Command, "command", SAMPLE_QOS)

        def step(name: str, *args: str, wait: float = 1.0) -> None:
            n_js, n_diag = len(rec["js"]), len(rec["diag"])
            res = lifecycle(node, *args)
            h.spin_for(wait)
            rec["steps"][name] = {
                "rc": res.returncode,
                "out": res.stdout + res.stderr,
                "js": rec["js"][n_js:],
                "diag": rec["diag"][n_diag:],
            }

        assert h.spin_until(lambda: len(rec["diag"]) > 0, 30.0), plant.text()
        step("get0", "get", wait=1.5)
        step("configure", "set", "configure")
        step("activate", "set", "activate")
        assert h.spin_until(lambda: pub.get_subscription_count() > 0, 20.0)
        cmd = Command()
        cmd.data = 3.0  # unstamped: answers the newest sample
        pub.publish(cmd)
        rec["applied"] = h.spin_until(lambda: bool(rec["ap"]) and rec["ap"][-1].data == 3.0, 30.0)
        step("reconfigure", "set", "configure", wait=0.2)  # not from active: refused
        step("deactivate", "set", "deactivate", wait=1.5)
        step("get1", "get", wait=1.0)
        step("reactivate", "set", "activate", wait=0.0)
        # the reader may lag the 2 kHz samples by seconds: wait for those after the restart
        h.spin_until(lambda: sum(m.data == SAFE_PLANT for m in rec["ap"]) > 50, 30.0)
        rec["log"] = plant.text()
        rec["exit"] = plant.stop()
    return rec


def test_unconfigured_plant_publishes_nothing_and_says_so(plant_run):
    s = plant_run["steps"]
    assert s["get0"]["rc"] == 0 and s["get0"]["out"].startswith("unconfigured"), s["get0"]
    assert "configure" in s["get0"]["out"]  # the available transitions are listed
    assert s["get0"]["js"] == []
    diag = s["get0"]["diag"]
    from diagnostic_msgs.msg import DiagnosticStatus

    assert diag and diag[-1].hardware_id == "life_plant"
    assert diag[-1].level == DiagnosticStatus.WARN
    assert diag[-1].message.startswith("unconfigured")
    assert s["configure"]["rc"] == 0 and "now inactive" in s["configure"]["out"]
    assert s["configure"]["js"] == []  # configured, not yet active


def test_active_plant_runs_and_reports_ok(plant_run):
    s = plant_run["steps"]
    assert s["activate"]["rc"] == 0 and "now active" in s["activate"]["out"]
    assert len(s["activate"]["js"]) > 10
    # active; no controller sends commands, so the plant reports the silence (WARN)
    states = [{kv.key: kv.value for kv in d.values} for d in s["activate"]["diag"]]
    assert any(v["state"] == "active" for v in states)
    assert any(v["mode"] == "free_running" and int(v["sample"]) > 0 for v in states)
    assert s["reconfigure"]["rc"] == 1 and "refused" in s["reconfigure"]["out"]


def test_deactivate_stops_and_holds_the_safe_command_activate_resumes_from_it(plant_run):
    s = plant_run["steps"]
    assert plant_run["applied"]  # the command reached the amplifier
    assert s["deactivate"]["rc"] == 0 and "now inactive" in s["deactivate"]["out"]
    # stopped: every sample received since (a backlog in flight) is from before the stop
    assert s["get1"]["out"].startswith("inactive")
    stopped = [{kv.key: kv.value for kv in d.values} for d in s["get1"]["diag"]]
    assert stopped and stopped[-1]["state"] == "inactive"
    k_stop = int(stopped[-1]["sample"])
    late = s["deactivate"]["js"] + s["get1"]["js"]
    assert all(sample_index(m, T_PLANT) <= k_stop for m in late)
    assert plant_run["held"][-1].data == SAFE_PLANT
    assert any(
        d.message.startswith("inactive: holding the safe command")
        for d in s["deactivate"]["diag"] + s["get1"]["diag"]
    )
    assert s["reactivate"]["rc"] == 0
    fresh = [m for m in plant_run["js"] if sample_index(m, T_PLANT) > k_stop]
    assert len(fresh) > 20
    applied = [m.data for m in plant_run["ap"] if sample_index(m, T_PLANT) > k_stop]
    assert len(applied) > 20
    assert set(applied[5:]) == {SAFE_PLANT}  # no controller: the safe command
    ks = [sample_index(m, T_PLANT) for m in fresh]
    assert ks[0] == k_stop + 1 and np.all(np.diff(ks) >= 1), "it goes on from the stop"
    assert plant_run["exit"] == 0


def test_bad_configuration_leaves_the_controller_unconfigured(tmp_path):
    ns = "/life_bad"
    params = {"plant": "no_such_preset", "autostart": False}
    with node_process("controller_node", params, ns, tmp_path / "c.log") as ctrl:
        assert lifecycle(f"{ns}/controller_node", "get").stdout.startswith("unconfigured")
        res = lifecycle(f"{ns}/controller_node", "set", "configure")
        assert res.returncode == 1 and "now unconfigured" in res.stdout
        assert ctrl.wait_log("configure failed: preset 'no_such_preset'", 10.0), ctrl.text()
        assert ctrl.stop() == 0


def test_no_such_node_is_exit_2():
    res = lifecycle("/nobody/here", "get", "--timeout", "1")
    assert res.returncode == 2 and "no managed node /nobody/here" in res.stdout


@pytest.fixture(scope="module")
def pair_run(tmp_path_factory):
    """Lock-step plant + PID controller; deactivate and re-activate the controller."""
    from piezo_msgs.msg import Command, Reference
    from piezo_ros.nodes.qos import SAMPLE_QOS

    ns = "/life_pair"
    tmp = tmp_path_factory.mktemp("pair")
    rec: dict = {"eff": {}}
    plant_params = {"lockstep_timeout": 0.2, "wait_for_nodes": ["controller_node"]}
    ctrl_params = {"use_sim_time": True, "safe_command": SAFE_CTRL, "watchdog_min_timeout": 5.0}
    with (
        harness("life_ref", ns) as h,
        node_process("plant_node", plant_params, ns, tmp / "plant.log") as plant,
        node_process("controller_node", ctrl_params, ns, tmp / "ctrl.log") as ctrl,
    ):
        pub_r = h.node.create_publisher(Reference, "reference", SAMPLE_QOS)
        h.node.create_subscription(
            Command,
            "applied_command",
            lambda m: rec["eff"].__setitem__(sample_index(m, 0.0005), m.data),
            SAMPLE_QOS,
        )
        assert h.spin_until(lambda: pub_r.get_subscription_count() > 0, 30.0), ctrl.text()
        ref = Reference(name=["axis"])
        ref.position = [2.0e-5]  # stamped 0: the newest set-point for every sample
        pub_r.publish(ref)
        assert h.spin_until(lambda: len(rec["eff"]) > 1500, 60.0), plant.text()
        node = f"{ns}/controller_node"
        eff = rec["eff"]
        rec["deactivate"] = lifecycle(node, "set", "deactivate")
        # the plant times out and holds what it was last sent (the reader may lag: by data)
        h.spin_until(lambda: SAFE_CTRL in eff.values(), 60.0)
        rec["k_safe"] = min((k for k, e in eff.items() if e == SAFE_CTRL), default=None)
        rec["activate"] = lifecycle(node, "set", "activate")
        k_safe = rec["k_safe"] if rec["k_safe"] is not None else max(eff)
        h.spin_until(lambda: any(k > k_safe and e != SAFE_CTRL for k, e in eff.items()), 60.0)
        h.spin_for(1.0)
        rec["ctrl_log"] = ctrl.text()
        rec["plant_log"] = plant.text()
    return rec


def test_deactivated_controller_leaves_its_safe_command_held(pair_run):
    assert pair_run["deactivate"].returncode == 0, pair_run["deactivate"].stdout
    assert pair_run["k_safe"] is not None, pair_run["plant_log"][-800:]
    eff, k = pair_run["eff"], pair_run["k_safe"]
    # held over the timeouts that follow (lockstep_timeout 0.2 s each)
    assert [eff.get(j) for j in range(k, k + 3)] == [SAFE_CTRL] * 3


def test_reactivated_controller_starts_from_the_held_command(pair_run):
    assert pair_run["activate"].returncode == 0, pair_run["activate"].stdout
    eff, k_safe = pair_run["eff"], pair_run["k_safe"]
    new = [eff[k] for k in sorted(eff) if k > k_safe and eff[k] != SAFE_CTRL]
    assert new, pair_run["ctrl_log"][-800:]
    u_before = eff[max(k for k in eff if k < k_safe)]
    # from the held 0.5 V: only the integral action on the error built up meanwhile, far from
    # a jump back to the command before the deactivation
    assert abs(u_before - SAFE_CTRL) > 0.5
    assert abs(new[0] - SAFE_CTRL) < 0.2 * abs(u_before - SAFE_CTRL), (new[0], u_before)
    assert math.isfinite(new[-1])
