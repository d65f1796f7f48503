"""The paper's Table 1 beside this work's results (one or more run directories).

    python scripts/paper_comparison.py outlet=runs/paper-outlet mean=runs/paper-mean > table.md
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cosim.report import paper_comparison_markdown


def main(argv=None) -> int:
    args = argv if argv is not None else sys.argv[1:]
    runs = {}
    for a in args:
        label, _, path = a.partition("=")
        runs[label] = json.loads((Path(path) / "results.json").read_text())
    print(paper_comparison_markdown(runs))
    for label, res in runs.items():
        c = res.get("closure", {})
        print(f"- {label}: closure without FSI at pH {c.get('pH_no_fsi')}, with FSI (extrapolated) at pH "
              f"{c.get('pH_fsi_extrapolated')}")
        for st in res["stages"]:
            print(f"  - pH {st['pH']:.2f}: flow rate {st['flow_rate_no_fsi_m3s']:.4g} -> {st['flow_rate_fsi_m3s']:.4g} "
                  f"m^3/s, coupling iterations {st['coupling_iterations']}, wall time {st['wall_time_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
