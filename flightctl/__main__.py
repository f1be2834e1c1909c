"""``python -m flightctl`` is the same as the ``flightctl`` command."""

import sys

from flightctl.cli import main

sys.exit(main())
