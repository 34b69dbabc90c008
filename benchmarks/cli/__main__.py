"""``python -m benchmarks.cli``: ``fdd-bench``."""

import sys

from benchmarks.cli import main

sys.exit(main())
