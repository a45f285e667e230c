"""Per-stage timing of the control tick for every bundled robot (median and p99).

Usage: python benchmarks/bench_tick.py [--ticks N] [--robots NAME ...] [--json PATH]
(the same as ``qp-bimanual bench``).
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
