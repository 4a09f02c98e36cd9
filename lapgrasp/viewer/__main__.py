"""``python -m lapgrasp.viewer``: the viewer server (:func:`lapgrasp.viewer.server.serve`), as ViewerServer runs it."""

import sys

from .server import serve

sys.exit(serve())
