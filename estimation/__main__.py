"""``python -m estimation``: the command line (:mod:`estimation.tools.cli`)."""

import sys

from .tools.cli import main

sys.exit(main())
