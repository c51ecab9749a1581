"""piezo_ros.diagnose (see docs/CONTRACTS.md)."""
