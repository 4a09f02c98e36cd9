"""Old module names that still import, with a :class:`DeprecationWarning`, for one release."""

from __future__ import annotations

import importlib
import sys
import warnings

#: Each moved module's old name and its new one.
MOVED = {
    "lapgrasp.paper": "lapgrasp.experiments.paper",
    "lapgrasp.compare": "lapgrasp.experiments.compare",
    "lapgrasp.compare_payload": "lapgrasp.experiments.compare_payload",
    "lapgrasp.compare_trocar": "lapgrasp.experiments.compare_trocar",
    "lapgrasp.report": "lapgrasp.experiments.report",
    "lapgrasp.viewer_server": "lapgrasp.viewer.server",
}


def alias(old: str) -> None:
    """Make the module ``old`` the module it moved to, warning once per import.

    Args:
        old: The old module's name, a key of :data:`MOVED` (its shim passes ``__name__``).
    """
    new = MOVED[old]
    warnings.warn(f"{old} is now {new}; import it from there (the old name goes in the next release)",
                  DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
