"""piezo_ros.cli: the command-line front ends (see docs/CONTRACTS.md).

piezo-ros, piezo-bag, piezo-ident and piezo-diagnose; each module has ``build_parser()`` and
``main(argv=None) -> int`` and is reached through its console script, so the package itself
exports nothing (importing it loads no CLI and no rclpy).
"""

__all__: list[str] = []
