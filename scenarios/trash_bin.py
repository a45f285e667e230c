"""Scenario (Study 2, fixed offset): move a bin resting between the two hands from a table
in front to a table on the left, with a simulated operator; scored by kinematic rules
(``qp_bimanual/scenarios/trash_bin.py`` documents them and their tolerances).

    python scenarios/trash_bin.py                       # live viewer, real time
    python scenarios/trash_bin.py --headless --json -   # score as JSON
    python scenarios/trash_bin.py --condition unassisted --seed 3

Every option of ``qp-bimanual run trash_bin`` is accepted (this script is that command).
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "trash_bin", *sys.argv[1:]]))
