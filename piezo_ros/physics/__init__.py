"""piezo_ros.physics (see docs/CONTRACTS.md)."""
