"""Z-width bench on E1's yaw axis: the passivity boundary b* found by the bench beside the
Colgate-Schenkel line K T / 2 + |B| (`--json`: one JSON object)."""

from __future__ import annotations

import argparse
import json

from telesar.experiments.zwidth import T, YawRig, colgate_line

CASES = ((200.0, 0.0), (1000.0, 0.0), (1000.0, 0.3), (3000.0, 0.5), (300.0, -0.1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rig = YawRig()
    rows = []
    for K, B in CASES:
        b = rig.boundary(K, B)
        line = colgate_line(K, B)
        rows.append(
            {
                "K": K,
                "B": B,
                "b_star": round(b, 5),
                "line": line,
                "error_pct": round(100 * (b - line) / line, 2),
            }
        )
    out = {"T_s": T, "units": "K [N m/rad], B and b [N m s/rad] (yaw joint)", "cases": rows}
    if args.json:
        print(json.dumps(out))
    else:
        for r in rows:
            print(
                f"K {r['K']:7g}  B {r['B']:5g}  b* {r['b_star']:.4f}  line {r['line']:.4f}  ({r['error_pct']:+.2f} %)"
            )


if __name__ == "__main__":
    main()
