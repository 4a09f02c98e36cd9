"""Deprecated: moved to :mod:`lapgrasp.viewer.server` (the old name imports, with a warning, for one release).

``python -m lapgrasp.viewer_server`` still runs the server too (now ``python -m lapgrasp.viewer``).
"""

import sys

from ._moved import alias

alias(__spec__.name)  # __name__ is "__main__" when run with python -m

if __name__ == "__main__":
    from .viewer.server import serve

    sys.exit(serve())
