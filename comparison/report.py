"""The frame every report shares: an HTML page, table rows, number formats, a run's size and
notes from its record, and matplotlib without a display. Each scenario writes its own section."""
from __future__ import annotations

import html
import math


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def page(title: str, body: str) -> str:
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}th{{background:#eee}}</style></head><body>
<h1>{html.escape(title)}</h1>
{body}
</body></html>
"""


def row(cells, tag="td") -> str:
    return "<tr>" + "".join(f"<{tag}>{html.escape(str(c))}</{tag}>" for c in cells) + "</tr>"


def pct(value) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3%}"


def size(rec: dict) -> str:
    """A run's size from its record's counts: atoms (and fluid, body) or cells (and component)."""
    c = rec["counts"]
    if "atoms" in c:
        parts = [f"{c.get('fluid_atoms')} fluid"] + ([f"{c['body_atoms']} body"] if "body_atoms" in c else [])
        return f"{c['atoms']} atoms ({', '.join(parts)})"
    text = f"{c.get('cells', 0)} cells"
    if "cells_y" in c:
        text += f" ({c['cells_y']} x {c['cells_z']})"
    if "component_cells" in c:
        text += f" ({c['component_cells']} in the component), {c.get('steps')} steps"
    if "orientations" in c:
        text = f"{c['orientations']} orientations, up to {text}"
    return text


def notes(rec: dict) -> str:
    """The record's message and the diagnostics a reader checks first."""
    d = rec["diagnostics"]
    parts = [rec["message"]] if rec["message"] else []
    if "density_spread" in d:
        parts.append(f"density spread {d['density_spread']:.2e}, lost atoms {d['lost_atoms']}")
    if "wall_offset_m" in d:
        parts.append(f"wall offset {d['wall_offset_m'] * 1e6:.3f} um")
    if "final_residual" in d:
        parts.append(f"final Ux residual {d['final_residual']:.1e}")
    if "steady" in d:
        parts.append(f"steady {d['steady']}")
    if "density_ratio" in d:
        parts.append(f"body density ratio {d['density_ratio']:g}")
    if "caveat" in d:                       # an engine's measured limit for this observable
        parts.append(d["caveat"])
    return "; ".join(parts)
