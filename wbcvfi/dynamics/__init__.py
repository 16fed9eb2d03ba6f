"""Robot dynamics from Gauss's principle of least constraint in DQ algebra (thesis chapter 5).

- :class:`DQGP` — Algorithm 5.1: M, C, g and tau of fixed-base chains and trees (5.15)-(5.20);
- :class:`GibbsAppell`, :class:`Kane` — the Gibbs-Appell (5.22)-(5.29) and Kane (5.30)-(5.37) routes;
- :func:`udwadia_kalaba`, :func:`lagrange_multipliers`, :class:`ConstrainedDQGP` — constraints
  A q_dd = b (5.39)-(5.48), Appendix B;
- :class:`FloatingBaseDQGP` — humanoid with z = [q; vec8(x_p)] and the unit-norm constraint (5.49)-(5.59);
- :mod:`wbcvfi.dynamics.cost` — operation counts of Tables 5.2-5.4.

All of them take one sample or a batch of samples (leading axis) and never call Pinocchio's
dynamics or Jacobian algorithms; Pinocchio supplies the model only.
"""

from wbcvfi.dynamics.bodies import BodyInertias, generalized_inertia, s_omega_psi, skew
from wbcvfi.dynamics.constrained import (
    ConstrainedDQGP,
    constrained_form,
    constraint_function,
    lagrange_multipliers,
    planar_rolling_constraint,
    spd_sqrt,
    udwadia_kalaba,
)
from wbcvfi.dynamics.floating_base import FloatingBaseDQGP, unit_norm_constraint
from wbcvfi.dynamics.gauss import DQGP, DynamicsTerms, assemble_terms
from wbcvfi.dynamics.gibbs_appell import GibbsAppell
from wbcvfi.dynamics.kane import Kane

__all__ = [
    "BodyInertias",
    "ConstrainedDQGP",
    "DQGP",
    "DynamicsTerms",
    "FloatingBaseDQGP",
    "GibbsAppell",
    "Kane",
    "assemble_terms",
    "constrained_form",
    "constraint_function",
    "generalized_inertia",
    "lagrange_multipliers",
    "planar_rolling_constraint",
    "s_omega_psi",
    "skew",
    "spd_sqrt",
    "udwadia_kalaba",
    "unit_norm_constraint",
]
