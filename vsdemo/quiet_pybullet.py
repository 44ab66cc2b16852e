"""PyBullet, imported without the line its C module prints on stderr at import.

``pybullet build time: ...`` came before every run's output, even with ``--quiet``, and twice in
the UI (its process and the loop's). The import runs with file descriptor 2 sent to a temporary
file; whatever else it printed there (an import error's explanation, say) is passed on to
stderr, also when the import fails.
"""

from __future__ import annotations

import os
import sys
import tempfile

BUILD_TIME_LINE = "pybullet build time"


def _import_quietly():
    try:
        sys.stderr.flush()
        caught = tempfile.TemporaryFile()
        saved = os.dup(2)
    except (OSError, AttributeError, ValueError):  # no stderr or no temporary file: a plain import
        import pybullet
        return pybullet
    with caught:
        os.dup2(caught.fileno(), 2)
        try:
            import pybullet
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            rest = [line for line in caught.read().decode(errors="replace").splitlines()
                    if not line.startswith(BUILD_TIME_LINE)]
            if rest:
                print("\n".join(rest), file=sys.stderr)
    return pybullet


pybullet = _import_quietly()
