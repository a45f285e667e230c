"""Scenario: the default robot follows a scripted two-hand motion in the meshcat viewer.

The motion: the right hand reaches out and back, the hands come together and part, then
both hands circle together with some wrist rotation (tremor-like noise on top). Run from
a checkout:

    python scenarios/demo.py                 # live viewer (URL printed), 20 s real time
    python scenarios/demo.py --headless      # no viewer, faster than real time
    python scenarios/demo.py --robot talos --record demo.html

Every option of ``qp-bimanual demo`` is accepted (this script is that command).
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["demo", *sys.argv[1:]]))
