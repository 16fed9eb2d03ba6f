"""wbcvfi: whole-body control with vector field inequalities and dual-quaternion dynamics.

Data flows one way: robot model (:mod:`wbcvfi.robots`) -> kinematics (:mod:`wbcvfi.kinematics`)
-> primitives and distances (:mod:`wbcvfi.dq`, :mod:`wbcvfi.vfi`) -> VFI rows -> QP
(:mod:`wbcvfi.control`) -> command -> plant (:mod:`wbcvfi.sim`) -> log -> report
(:mod:`wbcvfi.runner`, :mod:`wbcvfi.viz`).

numba's cache of the compiled kernels goes to the user's cache directory, not into the installed
package (which may be read-only or shared), see :func:`numba_cache_dir`, in a folder of its own for each version
of the kernels' sources (:func:`kernel_fingerprint`).
"""

from __future__ import annotations

import hashlib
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


def kernel_fingerprint(package: Path | None = None) -> str:
    """16 hex digits of SHA-1 over the relative paths and contents of the package's modules that use numba.

    numba checks a cached kernel against its own source file's time stamp only: a kernel whose callee in another
    module changed (an edit, a ``git pull`` into an editable install) would load its stale machine code, which
    inlines the old callee, and compute with it. Each version of these sources therefore gets its own cache
    folder (``numba_cache_dir() / "src-<fingerprint>"``), compiled afresh once; older folders are left in place
    (delete them at will)."""
    root = Path(__file__).resolve().parent if package is None else Path(package)
    digest = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        data = path.read_bytes()
        if b"numba" in data:
            digest.update(path.relative_to(root).as_posix().encode() + b"\0" + data + b"\0")
    return digest.hexdigest()[:16]


def _configure_numba_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` (inherited by subprocesses) before numba is first imported: the folder of this
    version of the kernels' sources (:func:`kernel_fingerprint`) in :func:`numba_cache_dir`."""
    root, leaf = numba_cache_dir(), f"src-{kernel_fingerprint()}"
    os.environ["NUMBA_CACHE_DIR"] = str(root if root.name == leaf else root / leaf)  # (inherited: not twice)
    if "numba" in sys.modules:  # numba read its configuration at import: re-read it
        from numba.core import config

        config.reload_config()


_configure_numba_cache()
