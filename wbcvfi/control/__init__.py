"""QP controllers of wbcvfi: the velocity QP (3.1), the acceleration QP (3.3)-(3.4), the
hierarchical levels (3.5)-(3.6) and torque control (3.7), on a re-used dense QP solver.

QP layer: :class:`QPProblem`, :class:`QPSolver`, :class:`QPResult` (:mod:`wbcvfi.control.qp`)
and slack relaxation :class:`SlackOptions` (:mod:`wbcvfi.control.slack`).
"""

from wbcvfi.control.qp import QPProblem, QPResult, QPSolver
from wbcvfi.control.slack import SafetyRelaxationWarning, SlackOptions

__all__ = ["QPProblem", "QPResult", "QPSolver", "SlackOptions", "SafetyRelaxationWarning"]
