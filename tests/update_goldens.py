"""Rewrite the golden files from the current compiler (run on purpose, commit alone)."""
import csv

from .golden_cases import CASES, GOLDEN, equations_text, sampled_result


def main():
    GOLDEN.mkdir(exist_ok=True)
    for name, path in CASES.items():
        (GOLDEN / f"{name}.equations.txt").write_text(equations_text(path))
        time, cols = sampled_result(path)
        with open(GOLDEN / f"{name}.csv", "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["time"] + list(cols))
            for i, t in enumerate(time):
                w.writerow([repr(float(t))] + [repr(float(cols[n][i])) for n in cols])
        print("wrote", name)


if __name__ == "__main__":
    main()
