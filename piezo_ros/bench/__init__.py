"""piezo_ros.bench: the benchmarks behind ``make bench-*`` (see docs/CONTRACTS.md).

Each module runs as ``python -m piezo_ros.bench.<name>`` and writes its JSON to
bench_output/, so the package itself exports nothing.
"""

__all__: list[str] = []
