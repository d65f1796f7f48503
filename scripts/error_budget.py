"""The answer's error budget: what each choice (mesh level, coupling tolerance, pipe length, flow model)
costs in accuracy and in time, from the committed studies (cosim.budget.error_budget; nothing is run).

Writes benchmarks/error_budget.csv and docs/figures/error_budget.png: FAR error and flow-rate error against
the cost of the computation that carries each choice, one panel per pH, the sources and the flow models told
apart. The same table prints with ``cosim accuracy --budget``. Then prints each flow choice against the
default's band (cosim.budget.model_choices) and the one the default must be (``default_choice``).

    python scripts/error_budget.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from cosim.budget import BUDGET_COLUMNS, DEFAULT_BAND, default_choice, error_budget, model_choices
from cosim.casedir import write_csv

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "benchmarks" / "error_budget.csv"
FIGURE = ROOT / "docs" / "figures" / "error_budget.png"
#: Marker and colour of each source of error in the figure.
STYLE = {"mesh": ("o-", "tab:blue"), "coupling tolerance": ("^", "tab:green"), "domain length": ("s", "tab:brown"),
         "flow model": ("D", "tab:red"), "3D reference": ("*", "black")}


def figure(rows: list[dict], path: Path) -> None:
    """Error against cost, FAR (points) and flow rate (%) for each pH of the flow-model study."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    phs = sorted({r["pH"] for r in rows if r["source"] == "flow model"})
    fig, axes = plt.subplots(2, len(phs), figsize=(5.5 * len(phs), 8), squeeze=False)
    for col, pH in enumerate(phs):
        for row, (key, scale, label) in enumerate((("far_error", 100.0, "FAR error (points)"),
                                                  ("flow_rate_error", 100.0, "flow-rate error (%)"))):
            ax = axes[row][col]
            for source, (marker, colour) in STYLE.items():
                pts = [(r["cost_s"], scale * r[key], r["choice"]) for r in rows
                       if r["pH"] == pH and r["source"] == source and r[key] and r["cost_s"]]
                if not pts:
                    continue
                pts.sort()
                t, e, names = zip(*pts, strict=True)
                ax.loglog(t, e, marker, color=colour, label=source, ms=6)
                for ti, ei, n in pts:
                    ax.annotate(n, (ti, ei), fontsize=6, xytext=(3, 3), textcoords="offset points")
            ax.set(xlabel="cost of the computation (s)", ylabel=label, title=f"pH {pH:g}")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7)
    fig.suptitle("Error budget: each choice's error against its cost (benchmarks/error_budget.csv)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main() -> int:
    rows = error_budget()
    write_csv(rows, CSV)
    figure(rows, FIGURE)
    for r in rows:
        print(", ".join(f"{k}={r[k]:.4g}" if isinstance(r[k], float) else f"{k}={r[k]}" for k in BUDGET_COLUMNS
                        if r[k] is not None))
    print(f"written {CSV} and {FIGURE}")
    print("flow choices, cheapest first: CPU s summed over the pH values, the largest distance from the 3D reference "
          f"beyond its uncertainty (band: flow rate {DEFAULT_BAND['flow_rate_fsi_m3s']:.0%}, "
          f"FAR {100 * DEFAULT_BAND['far']:g} points)")
    for c in model_choices():
        excess = ", ".join(f"{k} {v:+.3g}" for k, v in c["excess"].items())
        print(f"  {c['label']:30s} {c['cost_s']:8.1f}  {excess}  {'within' if c['within'] else 'not within'}")
    best = default_choice()
    print(f"the default must be: {best['label'] if best else 'none (no choice is within the band)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
