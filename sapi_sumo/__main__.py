import sys

from sapi_sumo.cli import main

sys.exit(main())
