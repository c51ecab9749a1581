"""``python -m piezo_ros.demo``."""

from piezo_ros.demo.cli import main

raise SystemExit(main())
