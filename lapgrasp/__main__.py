"""``python -m lapgrasp``: the same as the ``lapgrasp`` command."""

import sys

from .cli import main

sys.exit(main())
