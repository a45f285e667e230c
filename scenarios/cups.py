"""Scenario (Study 2, one hand seeking): stack six cups from two rows of three, using
both hands, without knocking the others over. The operator is simulated; kinematic
rules score the trial (``qp_bimanual/scenarios/cups.py`` documents them). Run
``python scenarios/cups.py [--headless] [--json -] [--seed S]``; it takes every option of
``qp-bimanual run cups``.
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "cups", *sys.argv[1:]]))
