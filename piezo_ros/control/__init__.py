"""piezo_ros.control (see docs/CONTRACTS.md)."""
