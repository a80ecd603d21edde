"""`python -m sapi_sumo`: the command line (cli.py)."""

import sys

from sapi_sumo.cli import main

sys.exit(main())
