"""`python -m sapi_sumo`: the command line (cli.py)."""

import sys

try:
    from sapi_sumo.cli import main
except KeyboardInterrupt:  # Ctrl-C while Python imports the command line: nothing started
    sys.exit(130)

sys.exit(main())
