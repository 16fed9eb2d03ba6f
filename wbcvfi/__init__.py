"""wbcvfi: whole-body control with vector field inequalities and dual-quaternion dynamics.

Data flows one way: robot model (:mod:`wbcvfi.robots`) -> kinematics (:mod:`wbcvfi.kinematics`)
-> primitives and distances (:mod:`wbcvfi.dq`, :mod:`wbcvfi.vfi`) -> VFI rows -> QP
(:mod:`wbcvfi.control`) -> command -> plant (:mod:`wbcvfi.sim`) -> log -> report
(:mod:`wbcvfi.runner`, :mod:`wbcvfi.viz`).

numba's cache of the compiled kernels goes to the user's cache directory, not into the installed
package (which may be read-only or shared), see :func:`numba_cache_dir`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path

__version__ = "0.1.0"


def numba_cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """Folder of numba's on-disk cache for wbcvfi's compiled kernels (``cache=True``).

    In order of precedence: ``$WBCVFI_NUMBA_CACHE_DIR``; an already set ``$NUMBA_CACHE_DIR``;
    ``$XDG_CACHE_HOME/wbcvfi/numba``; the platform's user cache folder + ``wbcvfi/numba``
    (``~/.cache`` on Linux, ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows).
    """
    env = os.environ if environ is None else environ
    for key in ("WBCVFI_NUMBA_CACHE_DIR", "NUMBA_CACHE_DIR"):
        if env.get(key):
            return Path(env[key]).expanduser()
    if env.get("XDG_CACHE_HOME"):
        base = Path(env["XDG_CACHE_HOME"]).expanduser()
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif sys.platform == "win32" and env.get("LOCALAPPDATA"):
        base = Path(env["LOCALAPPDATA"])
    else:
        base = Path.home() / ".cache"
    return base / "wbcvfi" / "numba"


def _configure_numba_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` (inherited by subprocesses) before numba is first imported."""
    os.environ["NUMBA_CACHE_DIR"] = str(numba_cache_dir())
    if "numba" in sys.modules:  # numba read its configuration at import: re-read it
        from numba.core import config

        config.reload_config()


_configure_numba_cache()
