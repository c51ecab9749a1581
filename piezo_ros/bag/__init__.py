"""piezo_ros.bag (see docs/CONTRACTS.md)."""
