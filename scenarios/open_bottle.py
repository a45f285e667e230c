"""Scenario (Study 2, one hand fixed): hold a flip-top bottle with the left hand and
open and close its lid with the right, three times, with a simulated operator; scored
by kinematic rules (``qp_bimanual/scenarios/open_bottle.py`` documents them and their
tolerances).

    python scenarios/open_bottle.py                       # live viewer, real time
    python scenarios/open_bottle.py --headless --json -   # score as JSON

Every option of ``qp-bimanual run open_bottle`` is accepted (this script is that command).
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "open_bottle", *sys.argv[1:]]))
