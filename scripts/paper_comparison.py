"""The paper's Table 1 beside this work's results (one or more run directories), and what each transfer costs.

    python scripts/paper_comparison.py drained=runs/paper-drained mean=runs/paper-mean outlet=runs/paper-outlet \
        --figure docs/figures/far_transfers > table.md

Prints the Markdown table, the closure pH and per-stage flow rates of each run, a cost table (stage wall
time and gel time per stage, each run against the first one given, as ratios from the same runs), and with
``--figure STEM`` draws FAR against pH for every run beside the paper's points (STEM.png and STEM.pdf).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cosim.report import PNG_DPI, distinct_colours, figure_caption, paper_comparison_markdown, paper_table


def _cost_table(runs: dict[str, dict]) -> str:
    labels = list(runs)
    first = labels[0]
    head = "| pH | " + " | ".join(f"{lb}: stage s | gel s" for lb in labels)
    head += "".join(f" | {lb}/{first} stage | {lb}/{first} gel" for lb in labels[1:]) + " |"
    lines = [head, "|" + " --- |" * (1 + 2 * len(labels) + 2 * (len(labels) - 1))]
    totals = {lb: [0.0, 0.0] for lb in labels}
    for i, st in enumerate(runs[first]["stages"]):
        cells = [f"{st['pH']:.2f}"]
        for lb in labels:
            s = runs[lb]["stages"][i]
            cells += [f"{s['wall_time_s']:.1f}", f"{s['solid_time_s']:.2f}"]
            totals[lb][0] += s["wall_time_s"]
            totals[lb][1] += s["solid_time_s"]
        for lb in labels[1:]:
            s, b = runs[lb]["stages"][i], runs[first]["stages"][i]
            cells += [f"{s['wall_time_s'] / b['wall_time_s']:.2f}", f"{s['solid_time_s'] / b['solid_time_s']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    cells = ["all"]
    for lb in labels:
        cells += [f"{totals[lb][0]:.1f}", f"{totals[lb][1]:.2f}"]
    for lb in labels[1:]:
        cells += [f"{totals[lb][0] / totals[first][0]:.2f}", f"{totals[lb][1] / totals[first][1]:.2f}"]
    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def far_figure(runs: dict[str, dict], stem: Path) -> list[Path]:
    """FAR against pH for every run beside the paper's points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paper = paper_table()
    colours = distinct_colours(len(runs) + 1)
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ax.plot([p["pH"] for p in paper], [p["far_percent"] for p in paper], "o", color=colours[0], label="paper")
    for colour, (label, res) in zip(colours[1:], runs.items(), strict=True):
        st = [s for s in res["stages"] if s.get("far") is not None]
        ax.plot([s["pH"] for s in st], [100 * s["far"] for s in st], "-s", color=colour, ms=4,
                label=f"{label} ({figure_caption(res).split('; ')[0]})")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set(xlabel="pH", ylabel="flow-area reduction FAR (%)",
           title="FAR with FSI: the paper and this work's three load transfers")
    ax.legend(fontsize=8)
    fig.tight_layout()
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    fig.savefig(out[0], dpi=PNG_DPI)
    fig.savefig(out[1])
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=DIR", help="a label and a run directory with results.json")
    ap.add_argument("--figure", type=Path, metavar="STEM", help="write the FAR figure as STEM.png and STEM.pdf")
    args = ap.parse_args(argv)
    runs = {}
    for a in args.runs:
        label, _, path = a.partition("=")
        runs[label] = json.loads((Path(path) / "results.json").read_text())
    print(paper_comparison_markdown(runs))
    print()
    for label, res in runs.items():
        c = res.get("closure", {})
        print(f"- {label} ({figure_caption(res)}): closure without FSI at pH {c.get('pH_no_fsi')}, with FSI "
              f"(extrapolated) at pH {c.get('pH_fsi_extrapolated')}")
        for st in res["stages"]:
            print(f"  - pH {st['pH']:.2f}: flow rate {st['flow_rate_no_fsi_m3s']:.4g} -> {st['flow_rate_fsi_m3s']:.4g} "
                  f"m^3/s, coupling iterations {st['coupling_iterations']}, wall time {st['wall_time_s']:.1f} s")
    if len(runs) > 1:
        print()
        print(_cost_table(runs))
    if args.figure:
        for p in far_figure(runs, args.figure):
            print(f"written {p}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
