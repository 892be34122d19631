#!/usr/bin/env python3
"""Mean-face reconstruction error of LSCM vs the area-aware parameterisation at equal
control-point budgets (README table). Errors: % of the eye-corner distance over vertices 0..6705.

    /usr/bin/python3 experiments/compare_parameterisations.py [--budgets 1000 2000 3000]
"""
import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap)
    ap.add_argument("--budgets", type=int, nargs="+", default=[1000, 2000, 3000])
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    fk = tsm.read_facekit(a.ict, identity_modes=1, expressions=["jawOpen"])  # the mean is what is scored
    print("| budget | LSCM: control points, mean / p95 / max % | area-aware: control points, mean / p95 / max % |")
    print("|---|---|---|")
    for budget in a.budgets:
        cells = []
        for p in ("lscm", "area-aware"):
            m, r = tsm.build_model(fk, target_control_points=budget, parameterisation=p)
            cells.append(f"{m.control_points}, {r['mean_error_pct']:.3f} / {r['p95_error_pct']:.2f} / {r['max_error_pct']:.1f}")
        print(f"| ≈{budget} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
