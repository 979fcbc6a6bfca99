"""Plain-text tables printed by `kickbench run`, and the Markdown table writer of the
report (kickbench.report)."""
from __future__ import annotations

import math

from .results import TrialRow


def _f(v: float, fmt: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def markdown(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table, one line per list item: pandas' DataFrame.to_markdown (tabulate),
    the cells as given (already formatted: no number parsing, no padding, so a row reads
    `| a | b |` as the report always wrote it; the rule under the header is `|---|` per
    column, as before, where tabulate pads it to the widest cell)."""
    import pandas as pd
    frame = pd.DataFrame([[str(v) for v in r] for r in rows], columns=list(header), dtype=object)
    lines = frame.to_markdown(index=False, disable_numparse=True, stralign=None, numalign=None).splitlines()
    lines[1] = "|" + "---|" * len(header)
    return lines


def walk_table(rows: list[TrialRow]) -> str:
    lines = [f"{'backend':9s} {'case':20s} {'trial':>5s} {'walked s':>9s} {'travel m':>9s} {'fell':>5s} {'RTF':>6s}  error",
             "-" * 78]
    for r in rows:
        lines.append(f"{r.backend:9s} {r.case:20s} {r.trial:5d} {_f(r.walked_s, '.1f'):>9s} "
                     f"{_f(r.distance_travelled_m):>9s} {'yes' if r.fell else 'no':>5s} {_f(r.real_time_factor, '.1f'):>6s}  {r.error}")
    return "\n".join(lines)


def summary(sc, rows: list[TrialRow]) -> str:
    parts = []
    walks = [r for r in rows if r.approach == "walk"]
    kicks = [r for r in rows if r.approach != "walk"]
    if walks:
        parts.append(walk_table(walks))
    if kicks:
        from .paper_table import paper_table
        parts.append(paper_table(kicks))
    return "\n\n".join(parts)
