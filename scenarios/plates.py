"""Scenario (Study 2, self-handover): pick three plates with the right hand, pass each
to the left, and drop it into a rack on the left. The operator is simulated; kinematic
rules score the trial (``qp_bimanual/scenarios/plates.py`` documents them). Run
``python scenarios/plates.py [--headless] [--json -] [--seed S]``; it takes every option
of ``qp-bimanual run plates``.
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "plates", *sys.argv[1:]]))
