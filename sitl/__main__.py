"""``python -m sitl``: serve the simulated quadcopter over MAVLink (see sitl/cli.py and docs/sitl.md)."""

import sys

from sitl.cli import main

sys.exit(main())
