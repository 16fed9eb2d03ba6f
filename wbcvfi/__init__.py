"""wbcvfi: whole-body control with vector field inequalities and dual-quaternion dynamics.

Data flows one way: robot model (:mod:`wbcvfi.robots`) -> kinematics (:mod:`wbcvfi.kinematics`)
-> primitives and distances (:mod:`wbcvfi.dq`, :mod:`wbcvfi.vfi`) -> VFI rows -> QP
(:mod:`wbcvfi.control`) -> command -> plant (:mod:`wbcvfi.sim`) -> log -> report
(:mod:`wbcvfi.runner`, :mod:`wbcvfi.viz`).
"""

__version__ = "0.1.0"
