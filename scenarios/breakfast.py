"""Scenario (Study 1): the breakfast task, the paper's 15 sub-tasks (eggs, peppers,
salt, mixing, the bowl, juice, plates) in one 10-minute trial. Compare the conditions
with ``--condition single-arm|unassisted|assisted``. The operator is simulated;
kinematic rules score the trial (``qp_bimanual/scenarios/breakfast.py`` documents
them). Run ``python scenarios/breakfast.py [--headless] [--json -] [--seed S]``; it
takes every option of ``qp-bimanual run breakfast``.
"""

import sys

from qp_bimanual.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "breakfast", *sys.argv[1:]]))
