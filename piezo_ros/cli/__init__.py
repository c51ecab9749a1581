"""piezo_ros.cli (see docs/CONTRACTS.md)."""
