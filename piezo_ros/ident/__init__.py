"""piezo_ros.ident (see docs/CONTRACTS.md)."""
