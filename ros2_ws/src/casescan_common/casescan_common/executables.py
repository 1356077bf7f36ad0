"""Find a node executable ``lib/<package>/<executable>`` through the ament index."""
from __future__ import annotations

import os
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


class ExecutableNotFound(FileNotFoundError):
    """The package is not in the ament index, or has no such executable."""


def executable_path(package: str, executable: str) -> Path:
    """Return ``<prefix of package>/lib/<package>/<executable>``.

    :raises ExecutableNotFound: naming the package or the path, and the fix.
    """
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise ExecutableNotFound(f'package {package!r} is not installed (not in the ament '
                                 'index); build the workspace (make build) and source it '
                                 '(source setup.sh)') from None
    path = prefix / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise ExecutableNotFound(f'{package} has no executable {executable!r} ({path})')
    return path
