"""The real reference_node process following an in-test /clock.

Set-points are stamped k T, carry exactly ``make_reference(kind, **params)(k T)``, are sent
``lead_time`` ahead of the clock (not earlier), and the trajectory can be switched at run time
(sine -> triangle -> csv -> ramp -> multisine -> force), an invalid combination being rejected with
a reason.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nodes_support import harness, node_process

pytestmark = pytest.mark.ros

NS = "/ref_test"
RATE = 1000.0  # [Hz]
LEAD = 0.005  # [s]
SINE = "{amplitude: 2.0e-6, frequency: 5.0, offset: 1.0e-6}"
TRI = "{amplitude: 3.0e-6, frequency: 10.0}"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Publish /clock in steps of T; record the set-points and when they arrived."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rosgraph_msgs.msg import Clock

    from piezo_msgs.msg import Reference
    from piezo_ros.nodes.diagnostics import DIAGNOSTICS_QOS
    from piezo_ros.nodes.qos import CLOCK_QOS, SAMPLE_QOS

    tmp = tmp_path_factory.mktemp("ref")
    csv = tmp / "traj.csv"
    csv.write_text("t,x_um\n0.0,0.0\n0.1,5.0\n0.2,5.0\n")
    params = {"kind": "sine", "params": SINE, "rate": RATE, "lead_time": LEAD, "use_sim_time": True}
    got: list[tuple[int, float, float]] = []
    rec: dict = {"horizon_checks": [], "results": {}}
    with (
        node_process("reference_node", params, NS, tmp / "ref.log") as ref,
        harness("clock_master", NS) as h,
    ):
        pub = h.node.create_publisher(Clock, "/clock", CLOCK_QOS)

        def on_ref(m: Reference) -> None:
            t_ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            force = m.force[0] if len(m.force) else math.nan
            got.append((t_ns, m.position[0], force))

        sub = h.node.create_subscription(Reference, "reference", on_ref, SAMPLE_QOS)
        diagnostics: list = []
        h.node.create_subscription(
            DiagnosticArray, "/diagnostics", diagnostics.append, DIAGNOSTICS_QOS
        )
        client = AsyncParameterClient(h.node, f"{NS}/reference_node")
        assert h.spin_until(
            lambda: (
                pub.get_subscription_count() > 0
                and sub.get_publisher_count() > 0
                and client.services_are_ready()
            ),
            30.0,
        ), ref.text()
        h.spin_for(0.3)
        T = 1.0 / RATE
        clk = Clock()

        def tick(k: int) -> None:
            clk.clock.sec, clk.clock.nanosec = divmod(round(k * T * 1e9), 10**9)
            pub.publish(clk)
            want = round((k * T + LEAD) / T)  # newest stamp index that is due
            h.spin_until(lambda: got and got[-1][0] >= round(want * T * 1e9), 2.0)
            h.spin_for(0.003)
            rec["horizon_checks"].append((want, round(got[-1][0] / (T * 1e9)) if got else None))

        def switch(*pairs):
            fut = client.set_parameters_atomically([Parameter(n, value=v) for n, v in pairs])
            assert h.spin_until(fut.done, 10.0)
            return fut.result().result

        k = 0
        segments = []
        for name, pairs in (
            ("sine", ()),
            ("triangle", (("kind", "triangle"), ("params", TRI))),
            ("csv", (("kind", "csv"), ("params", f"{{path: {csv}, column: x_um, scale: 1.0e-6}}"))),
            ("ramp", (("kind", "ramp"), ("params", "{slope: 1.0e-4, start: 0.1, offset: 2.0e-6}"))),
            (
                "multisine",
                (
                    ("kind", "multisine"),
                    ("params", "{amplitudes: [1.0e-6, 5.0e-7], frequencies: [7.0, 31.0]}"),
                ),
            ),
            (
                "force",
                (
                    ("signal", "force"),
                    ("kind", "step"),
                    ("params", "{amplitude: 0.002, time: 0.0}"),
                ),
            ),
        ):
            if pairs:
                res = switch(*pairs)
                assert res.successful, res.reason
            segments.append((name, k, len(got)))
            for _ in range(40):
                tick(k)
                k += 1
        # /diagnostics after the last tick: stamped with the simulated time of the last /clock
        n_diag = len(diagnostics)
        h.spin_until(lambda: len(diagnostics) > n_diag, 10.0)
        rec["diagnostics"] = diagnostics[n_diag:]
        rec["last_clock_ns"] = round((k - 1) * T * 1e9)
        rec["results"]["bad"] = switch(("kind", "ramp"), ("params", "{amplitude: 1.0}"))
        rec["results"]["bad_yaml"] = switch(("params", "{amplitude: "))
        rec["log"] = ref.text()
        rec["exit"] = ref.stop()
    rec["got"], rec["segments"], rec["csv"], rec["T"] = got, segments, csv, 1.0 / RATE
    return rec


def test_stamps_are_contiguous_multiples_of_the_sample_time(run):
    """One set-point per sample, stamped round(k T) ns, none missing or repeated."""
    stamps = [g[0] for g in run["got"]]
    T = run["T"]
    assert stamps == [round(k * T * 1e9) for k in range(len(stamps))]


def test_setpoints_are_published_lead_time_ahead_not_earlier(run):
    """After /clock t, exactly the set-points up to t + lead_time have been sent."""
    for want, newest in run["horizon_checks"]:
        assert newest == want


def test_values_equal_the_pure_generators(run):
    """Each segment carries make_reference(kind, **params)(k T) (to rounding)."""
    from piezo_ros.control.references import make_reference

    T = run["T"]
    got = run["got"]
    gens = {
        "sine": make_reference("sine", amplitude=2.0e-6, frequency=5.0, offset=1.0e-6),
        "triangle": make_reference("triangle", amplitude=3.0e-6, frequency=10.0),
        "csv": make_reference("csv", path=str(run["csv"]), column="x_um", scale=1.0e-6),
        "ramp": make_reference("ramp", slope=1.0e-4, start=0.1, offset=2.0e-6),
        "multisine": make_reference(
            "multisine", amplitudes=[1.0e-6, 5.0e-7], frequencies=[7.0, 31.0]
        ),
        "force": make_reference("step", amplitude=0.002, time=0.0),
    }
    segs = run["segments"]
    for i, (name, _k0, start) in enumerate(segs):
        end = segs[i + 1][2] if i + 1 < len(segs) else len(got)
        part = got[start:end]
        assert len(part) >= 30, name
        t = np.round(np.array([g[0] for g in part]) / (T * 1e9)) * T  # k T, as the node
        if name == "force":
            assert all(math.isnan(g[1]) for g in part)
            np.testing.assert_allclose([g[2] for g in part], gens[name](t), rtol=1e-14, atol=0)
        else:
            np.testing.assert_allclose([g[1] for g in part], gens[name](t), rtol=1e-14, atol=0)
    # the switch took effect at the first set-point published after it
    assert np.ptp([g[1] for g in got[segs[2][2] : segs[3][2]]]) > 1e-7


def test_invalid_trajectory_rejected_with_reason_and_node_keeps_running(run):
    """ramp without slope and broken YAML: rejected with a reason; clean exit afterwards."""
    bad = run["results"]["bad"]
    assert not bad.successful and "ramp" in bad.reason
    assert not run["results"]["bad_yaml"].successful
    assert "not valid YAML" in run["results"]["bad_yaml"].reason
    assert run["exit"] == 0


def test_diagnostics_namespace_level_and_ros_time(run):
    from diagnostic_msgs.msg import DiagnosticStatus

    arr = run["diagnostics"][0]
    (st,) = [s for s in arr.status if s.name == f"{NS}/reference_node"]
    assert st.hardware_id == NS.strip("/") and st.level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in st.values}
    assert values["kind"] == "step" and values["signal"] == "force"
    assert arr.header.stamp.sec * 10**9 + arr.header.stamp.nanosec == run["last_clock_ns"]


def test_ready_once_clock_and_a_reader_are_matched(tmp_path):
    """``~/ready`` (a stage bringup's plant waits for it before sample 0) appears only once the
    node hears a /clock publisher and its set-points reach a reader: not with neither, not with
    a reader alone; with both it comes, and the first /clock then brings that reader every
    set-point from sample 0 on.  Without it the plant could start while this node's /clock
    reader was still unmatched: the trajectory began hundreds of samples late."""
    from rosgraph_msgs.msg import Clock

    from piezo_msgs.msg import Reference
    from piezo_ros.nodes.local_bus import has_subscribers
    from piezo_ros.nodes.qos import CLOCK_QOS, SAMPLE_QOS
    from piezo_ros.nodes.ready import matches_every_reader

    ns = "/ref_ready_test"
    ready = f"{ns}/reference_node/ready"
    params = {"kind": "sine", "params": SINE, "rate": RATE, "lead_time": LEAD, "use_sim_time": True}
    got: list[int] = []
    with (
        node_process("reference_node", params, ns, tmp_path / "ref.log") as ref,
        harness("ready_probe", ns) as h,
    ):
        assert h.spin_until(lambda: h.node.count_publishers(f"{ns}/reference") > 0, 60.0)
        h.spin_for(1.0)  # the node's checks run every 20 ms: time to (wrongly) say ready
        assert h.node.count_publishers(ready) == 0, "ready with no reader and no /clock"
        sub = h.node.create_subscription(
            Reference,
            "reference",
            lambda m: got.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
            SAMPLE_QOS,
        )
        assert h.spin_until(lambda: sub.get_publisher_count() > 0, 60.0), ref.text()
        h.spin_for(1.0)
        assert h.node.count_publishers(ready) == 0, "ready without a /clock publisher"
        clock = h.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        assert h.spin_until(lambda: h.node.count_publishers(ready) > 0, 60.0), ref.text()
        assert not got  # nothing before the first /clock
        # the writer's side too (this node's /clock reader and its time source's)
        assert h.spin_until(
            lambda: has_subscribers(clock) and matches_every_reader(h.node, clock), 60.0
        )
        clock.publish(Clock())  # t = 0
        n = round(LEAD * RATE) + 1  # samples 0 .. lead
        assert h.spin_until(lambda: len(got) >= n, 30.0), ref.text()
    assert got[:n] == [round(k / RATE * 1e9) for k in range(n)]
