import sys

from qp_bimanual.cli import main

sys.exit(main())
