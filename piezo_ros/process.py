"""Stopping child node processes: one escalation for the launcher, the demo and the soak."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Sequence

__all__ = ["stop_escalating"]

ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def stop_escalating(procs: Sequence[tuple[str, subprocess.Popen]], timeout: float, *,
                    group: bool, poll: float = 0.05) -> list[tuple[signal.Signals, list[str]]]:
    """SIGINT every running process, then SIGTERM, then SIGKILL, each given ``timeout`` s.

    ROS 2 nodes exit cleanly on SIGINT; the later signals are for nodes that hang.  ``group``
    signals the whole process group (children started with ``start_new_session``).  Returns,
    for each signal after which some were still running, the signal and their names.
    """
    stuck: list[tuple[signal.Signals, list[str]]] = []
    running = [(name, p) for name, p in procs if p.poll() is None]
    for sig in ESCALATION:
        if not running:
            break
        for _, p in running:
            try:
                if group:
                    os.killpg(p.pid, sig)
                else:
                    p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + timeout
        while running and time.monotonic() < deadline:
            running = [(name, p) for name, p in running if p.poll() is None]
            time.sleep(poll)
        if running:
            stuck.append((sig, [name for name, _ in running]))
    return stuck
