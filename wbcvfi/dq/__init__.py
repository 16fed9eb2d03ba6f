"""Dual-quaternion algebra on numpy arrays (..., 8) and geometric primitives (thesis App. A)."""

from wbcvfi.dq.algebra import *  # noqa: F401,F403
from wbcvfi.dq.algebra import __all__ as _alg_all
from wbcvfi.dq.primitives import *  # noqa: F401,F403
from wbcvfi.dq.primitives import __all__ as _prim_all
from wbcvfi.dq.quaternion import *  # noqa: F401,F403
from wbcvfi.dq.quaternion import __all__ as _q_all

__all__ = list(_alg_all) + list(_prim_all) + list(_q_all)
