"""Generator of large machine-like models: an RC ladder of N stages (a chain of 0/1 junctions).

Stage k: a 1-junction `j{k}` carrying the series resistor `r{k}` and a 0-junction `n{k}`
carrying the capacitor `c{k}`; an effort source drives stage 0.  Four bonds per stage
(the first one from the source), one state (the charge `c{k}.q`) per stage.

    python bench/ladder.py BONDS > ladder.bg
"""
from __future__ import annotations

import sys

BONDS_PER_STAGE = 4


def stages_for(bonds: int) -> int:
    """The number of stages whose ladder has about `bonds` bonds."""
    return max(1, bonds // BONDS_PER_STAGE)


def ladder_source(stages: int, name: str = "Ladder") -> str:
    """The .bg text of an RC ladder of `stages` stages (4 * stages bonds, `stages` states)."""
    lines = [f"model {name}", "  parameter r = 1.0;", "  parameter c = 1.0;", "  Se src(e = 1.0);"]
    prev = "src"
    for k in range(stages):
        lines += [f"  1 j{k};", f"  R r{k}(r = r);", f"  0 n{k};", f"  C c{k}(c = c);",
                  f"  bond {prev} -> j{k} -> n{k} -> c{k};", f"  bond j{k} -> r{k};"]
        prev = f"n{k}"
    lines += [f"  output q_last = c{stages - 1}.q;", f"end {name};"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(ladder_source(stages_for(int(sys.argv[1]))))
