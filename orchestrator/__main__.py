"""``python -m orchestrator`` is the ``onoff-cosim`` command."""

import sys

from orchestrator.cli import main

sys.exit(main())
