"""piezo_ros.grasp (see docs/CONTRACTS.md)."""
