"""``python -m onoff_cosim.orchestrator`` is the ``onoff-cosim`` command."""

import sys

from .cli.main import main

sys.exit(main())
