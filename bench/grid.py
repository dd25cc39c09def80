"""Generator of a model whose Jacobian is sparse but not banded: a 2-D grid of n x n tanks.

Tank (i, j) is a C `t_i_j` (capacitance `cap` = A / (rho g) = 1 m^2 / (1000 kg/m^3 * 9.81 m/s^2),
about 1e-4 m^3/Pa) on a 0-junction; each pair of neighbours is joined by a pipe: a 1-junction
carrying an R with the law f = g e + h e |e| (a laminar conductance g = 1e-6 m^3/(s Pa) and a
quadratic part, m^3/s for a pressure difference e in Pa: illustrative values, time constants of
about cap / g = 100 s).  A flow source fills tank (0, 0); tank
(n-1, n-1) drains through a linear R.  n^2 states; 2 n (n - 1) pipes: the Jacobian has n^2 + 4 n (n - 1)
non-zeros and half-bandwidths n (the states are ordered row by row).

    python bench/grid.py N > grid.bg
"""
from __future__ import annotations

import sys


def grid_source(n: int, name: str = "Grid") -> str:
    """The .bg text of the n x n grid of tanks."""
    lines = [f"model {name}", "  parameter cap = 1.02e-4;", "  parameter g = 1e-6;", "  parameter h = 1e-9;",
             "  parameter q_in = 1e-3;", "  parameter r_out = 1e4;", "  Sf fill(f = q_in);",
             "  R drain(r = r_out);"]
    for i in range(n):
        for j in range(n):
            lines += [f"  0 n_{i}_{j};", f"  C t_{i}_{j}(c = cap);", f"  bond n_{i}_{j} -> t_{i}_{j};"]
    pipes = [((i, j), (i + 1, j)) for i in range(n - 1) for j in range(n)]
    pipes += [((i, j), (i, j + 1)) for i in range(n) for j in range(n - 1)]
    for k, ((a, b), (c, d)) in enumerate(pipes):
        lines += [f"  1 p{k};", f"  R r{k}(f = g*e + h*e*abs(e));",
                  f"  bond n_{a}_{b} -> p{k};", f"  bond p{k} -> n_{c}_{d};", f"  bond p{k} -> r{k};"]
    lines += ["  bond fill -> n_0_0;", f"  bond n_{n - 1}_{n - 1} -> drain;",
              f"  output level_last = t_{n - 1}_{n - 1}.q;", f"end {name};"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(grid_source(int(sys.argv[1])))
