"""piezo_ros: piezoelectric micro/nano-positioning and micromanipulation for ROS 2 Jazzy.

Pure cores (``physics``, ``control``, ``ident``, ``grasp``, ``bag``, ``diagnose``) import no
rclpy; ``nodes`` and ``cli`` are thin adapters.  See docs/CONTRACTS.md.
"""

from __future__ import annotations

__all__ = ["__version__"]
__version__ = "0.1.0"
