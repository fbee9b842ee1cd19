"""The plots of a recovery map: thresholds against direction with their bands, and the
outcome of every run over magnitude x (direction, onset)."""

from __future__ import annotations

from typing import Any, Dict, List, Sequence

from balance_mpc.diagrams.map_runs import GROUP_FIELDS


def _label(d: Dict[str, Any]) -> str:
    return f"{d['model']} {d['strategy']} w{d['weights_index']} {d['push_duration_s']:g} s"


def plot_map(rows: Sequence[Dict[str, Any]], found: Sequence[Dict[str, Any]],
             title: str = ""):
    """A matplotlib Figure of a map (the caller saves it).

    Left: per model / strategy / weights / push duration, the threshold T (every
    criterion: filled; no fall and at rest only: open) against the push direction,
    with the band up to the largest recovered magnitude as a bar. Right: every run at
    its Delta-v, one line per (setting, direction, onset): green all criteria, orange
    at rest with a criterion failed, red fell or still moving.
    """
    from matplotlib.figure import Figure
    fig = Figure(figsize=(12, 5), layout="constrained")
    ax_t, ax_r = fig.subplots(1, 2, width_ratios=[1, 1.6])
    settings: List[str] = []
    for d in found:
        s = _label(d)
        if s not in settings:
            settings.append(s)
    labelled = set()
    for d in found:
        k = settings.index(_label(d))
        full = d["criterion"] == "recovered"
        x = d["direction_deg"] + 12 * (k - (len(settings) - 1) / 2) + (0 if full else 5)
        color = f"C{k}"
        if d["threshold_mps"] is not None:
            ax_t.plot(x, d["threshold_mps"], "o", color=color, ms=8,
                      mfc=color if full else "none",
                      label=None if k in labelled else settings[k])
            labelled.add(k)
            if full and d["band_mps"]:
                ax_t.bar(x, d["band_mps"], bottom=d["threshold_mps"], width=8,
                         color=color, alpha=0.3)
    ax_t.set_xticks([0, 180], ["forward (0)", "backward (180)"])
    ax_t.set_xlim(-60, 240)
    ax_t.set_ylim(bottom=0.0)
    ax_t.set_ylabel("threshold T: Delta-v (m/s)")
    ax_t.set_title("T (filled: all criteria, open: no fall + at rest); bar: band")
    ax_t.grid(alpha=0.3)
    if ax_t.get_legend_handles_labels()[0]:
        ax_t.legend(fontsize=7)
    lines: List[tuple] = []
    for r in rows:
        key = tuple(r[k] for k in GROUP_FIELDS)
        if key not in lines:
            lines.append(key)
    for r in rows:
        y = lines.index(tuple(r[k] for k in GROUP_FIELDS)) + 0.08 * max(r["seed"], -1) \
            + 0.08
        color = "tab:green" if r["recovered"] else "tab:orange" \
            if r["recovered_verdict"] else "tab:red"
        ax_r.plot(r["delta_v_mps"], y, "o" if r["seed"] < 0 else ".", color=color)
    ax_r.set_yticks(range(len(lines)), [
        f"{_label(dict(zip(GROUP_FIELDS, g)))}, {g[3]:g} deg, {g[4]}" for g in lines],
        fontsize=7)
    ax_r.set_xlabel("Delta-v = impulse / mass (m/s)")
    ax_r.set_title("runs: green all criteria, orange at rest but a criterion fails, "
                   "red fell / moving", fontsize=9)
    ax_r.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig
