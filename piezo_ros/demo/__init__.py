"""`make demo`: grasp, hold and release a 300 um wire with both schemes of Xu & Tan (2016) ch. 11.

Starts the gripper graph of config/bringup_gripper.yaml (plant, controller, force observer,
supervisor, recorder: one process each), asks the supervisor's ``grasp`` service for a
grasp-hold-release with the position/force switching scheme and then with position control and
force monitoring, stops the graph (the recorder closes the bag), and computes the figures of
Table 11.3 from the bag: position RMSE, force RMSE, overall time, plus the largest command jump
at a phase switch.  Writes demo_output/summary.json and one PNG per scheme.
"""

from __future__ import annotations

from piezo_ros.demo.analysis import BOOK_TABLE_11_3, analyse_bag, format_summary, load_record
from piezo_ros.demo.driver import SHORT_TIMINGS, DemoError, GraspDriver
from piezo_ros.demo.run import run_demo

__all__ = [
    "BOOK_TABLE_11_3",
    "SHORT_TIMINGS",
    "DemoError",
    "GraspDriver",
    "analyse_bag",
    "format_summary",
    "load_record",
    "run_demo",
]
