"""Operation counts of the DQGP algorithm (thesis §5.5, Tables 5.2-5.4) as functions of n.

Counts are (multiplications, additions) of real numbers for an n-DOF serial robot; link i has
index i = 1..n. Sums over links use sum i = n(n+1)/2 and sum i^2 = (n^2+n)(2n+1)/6 (5.64), (5.69).

Where the OCR of the tables is garbled the entries were re-derived from the per-link counts and
the summation rules of the text, and checked against the legible parts:

- C(M_GP) additions: sum(5i^2 + 30i) + (n-1) n^2 = 8/3 n^3 + 33/2 n^2 + 95/6 n;
- C(C_GP) additions: sum(5i^2 + 66i + 6) + (n-1) n^2 = 8/3 n^3 + 69/2 n^2 + 239/6 n ("239" legible);
- C(g_GP) additions: sum(2i + 24) + (n-1) n = 2 n^2 + 24 n (the total's legible "326 n^2" needs the 2);
- Table 5.4 DQGP: 4 n^3 + 386 n^2 + 401 n multiplications, 16/3 n^3 + 326 n^2 + 908/3 n additions,
  i.e. C(M) + C(C) + C(g) + C(J_xi) + C(J_xi_dot) + 2 C(A_{nxn} b) + 2 C(a + b) (text after (5.71)).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["OpCount", "link_costs", "table_5_2", "table_5_3", "table_5_4", "dqgp_cost"]


@dataclass(frozen=True)
class OpCount:
    """Numbers of real multiplications and additions."""

    mult: float
    add: float

    def __add__(self, other: "OpCount") -> "OpCount":
        return OpCount(self.mult + other.mult, self.add + other.add)

    def as_dict(self) -> dict[str, float]:
        return {"mult": self.mult, "add": self.add}


def _s1(n: int) -> float:
    return n * (n + 1) / 2


def _s2(n: int) -> float:
    return (n * n + n) * (2 * n + 1) / 6


def link_costs(i: int) -> dict[str, OpCount]:
    """Per-link counts (Tables 5.2 and 5.3, rows with i)."""
    return {
        "J_x": OpCount(189 * i - 48, 142 * i - 40),  # pose Jacobian (Adorno 2011)
        "J_x_dot": OpCount(312 * i, 268 * i - 8),
        "J_xi": OpCount(237 * i - 40, 184 * i - 40),  # (5.60)
        "J_xi_dot": OpCount(408 * i + 8, 358 * i - 8),  # (5.62)
        "M_i": OpCount(6 * i * i + 36 * i, 5 * i * i + 30 * i),  # (5.65)
        "C_i": OpCount(6 * i * i + 72 * i + 18, 5 * i * i + 66 * i + 6),  # (5.67)
        "g_i": OpCount(3 * i + 35, 2 * i + 24),  # (5.70)
    }


def table_5_2(n: int) -> dict[str, OpCount]:
    """All twist Jacobians and their derivatives of an n-link chain (Table 5.2, last two rows)."""
    return {
        "J_xi": OpCount(118.5 * n * n + 78.5 * n, 92 * n * n + 52 * n),
        "J_xi_dot": OpCount(204 * n * n + 212 * n, 179 * n * n + 171 * n),
    }


def table_5_3(n: int) -> dict[str, OpCount]:
    """M_GP (5.66), C_GP (5.68) and g_GP (5.71) (Table 5.3, last three rows)."""
    nn = (n - 1) * n * n  # adding n matrices n x n
    return {
        "M_GP": OpCount(6 * _s2(n) + 36 * _s1(n), 5 * _s2(n) + 30 * _s1(n) + nn),
        "C_GP": OpCount(6 * _s2(n) + 72 * _s1(n) + 18 * n, 5 * _s2(n) + 66 * _s1(n) + 6 * n + nn),
        "g_GP": OpCount(3 * _s1(n) + 35 * n, 2 * _s1(n) + 24 * n + (n - 1) * n),
    }


def dqgp_cost(n: int) -> OpCount:
    """Total cost of tau_GP (5.20): C(M) + C(C) + C(g) + C(J_xi) + C(J_xi_dot) + 2 C(A b) + 2 C(a + b)."""
    t2, t3 = table_5_2(n), table_5_3(n)
    total = t3["M_GP"] + t3["C_GP"] + t3["g_GP"] + t2["J_xi"] + t2["J_xi_dot"]
    matvec = OpCount(n * n, n * (n - 1))
    vecadd = OpCount(0, n)
    return total + matvec + matvec + vecadd + vecadd


def table_5_4(n: int) -> dict[str, OpCount]:
    """Cost comparison of Table 5.4 for an n-DOF serial robot."""
    return {
        "DQGP (this thesis)": dqgp_cost(n),
        "Classic Euler-Lagrange (Hollerbach 1980)": OpCount(412 * n - 277, 320 * n - 201),
        "DQ Newton-Euler (Silva et al. 2020)": OpCount(882 * n - 48, 724 * n - 40),
        "Classic Newton-Euler (Balafoutis 1994)": OpCount(150 * n - 48, 131 * n - 48),
    }
