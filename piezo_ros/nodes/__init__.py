"""piezo_ros.nodes (see docs/CONTRACTS.md)."""
