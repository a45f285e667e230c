"""Scenario: the default robot follows a simulated operator's two hands in the meshcat
viewer.

The motion comes from the action generator (``qp_bimanual.operators.submovement_operator``):
with the default seed, 20 s of a two-handed carry, one hand holding while the other
works, a handover and a reach, with tremor and postural drift. Run from a checkout:

    python scenarios/demo.py                 # live viewer (URL printed), 20 s real time
    python scenarios/demo.py --headless      # no viewer, faster than real time
    python scenarios/demo.py --robot talos --record demo.html

Every option of ``qp-bimanual demo`` is accepted (this script is that command).
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["demo", *sys.argv[1:]]))
