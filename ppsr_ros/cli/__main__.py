"""``python -m ppsr_ros.cli``: the same as ``ppsr``."""

from ppsr_ros.cli import main

raise SystemExit(main())
