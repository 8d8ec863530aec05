"""``python -m grasp_bench.cli``: the same command line as ``grasp-bench``."""

import sys

from grasp_bench.cli import main

sys.exit(main())
