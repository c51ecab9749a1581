from test_reliability_gripper import *  # noqa

def test_dump(run):
    print("\nERROR", run.get("error"))
    print({o.sensor_fault for o in run["nan_obs"]}, [o.sensor_fault for o in run["nan_obs"]][:30])
    st = run["states_after_sup_restart"]
    u = np.array([s.command for s in st])
    big = np.flatnonzero(np.abs(np.diff(u)) > 1.0)
    print("n", len(st), "first big", big[:5])
    i = int(big[0]) if big.size else 0
    for s in st[:5] + st[max(0, i - 25): i + 5]:
        print(f"  t={s.header.stamp.sec + s.header.stamp.nanosec*1e-9:.4f} {s.algorithm:9s} ref={s.reference:.6g} meas={s.measurement:.6g} u={s.command:.4f} hold={s.holding} {s.status}")
    for s in run["status_after_release"][:40]:
        print("  status", f"{s.header.stamp.sec + s.header.stamp.nanosec*1e-9:.4f}", s.phase, s.event, s.position_target, s.force_target, s.control_mode)
