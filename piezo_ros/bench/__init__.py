"""piezo_ros.bench (see docs/CONTRACTS.md)."""
