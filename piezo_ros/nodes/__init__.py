"""piezo_ros.nodes: the rclpy adapters around the pure cores (see docs/CONTRACTS.md).

Each node module has ``main(args=None)`` and is reached through its executable
(``ros2 run piezo_ros <node>``), so the package itself exports nothing: importing it must not
import rclpy.
"""

__all__: list[str] = []
