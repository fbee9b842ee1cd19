"""`python -m balance_mpc.diagrams ...` is the `balance-mpc` command line."""

import sys

from balance_mpc.diagrams.cli import main

sys.exit(main(sys.argv[1:]))
