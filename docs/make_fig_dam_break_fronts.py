"""Front position against time for the thesis dam break (cf. thesis Figure 5-5).

Runs the four shipped dam-break scenarios (one-phase granular, one-phase 10 m mixture,
two-phase low and high permeability) and plots the front distance from the channel's
upstream end (x = 0) over 0-2 s: solid and fluid fronts per two-phase case, one line per
one-phase case. Writes docs/dam_break_fronts.png.

    python docs/make_fig_dam_break_fronts.py
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from engine.api import simulate_scenario  # noqa: E402
from engine.config import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
OUT = ROOT / "docs" / "dam_break_fronts.png"


def fronts(name: str):
    scn = load_scenario(SCEN / f"{name}.toml")
    _, rec, _, choice = simulate_scenario(scn)
    t = [r["t"] for r in rec.rows]
    if choice["phases"] == 2:
        return t, {"solid": [r["solid_front_distance"] for r in rec.rows],
                   "fluid": [r["fluid_front_distance"] for r in rec.rows]}
    return t, {"mixture": [r["front_distance"] for r in rec.rows]}


def main() -> None:
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    cases = [
        ("dam_break_one_phase_granular", "one phase, granular (4 m dry)", "k", {"mixture": "-"}),
        ("dam_break_1d", "one phase, 10 m mixture", "0.5", {"mixture": "-."}),
        ("dam_break_two_phase_low_permeability", "two phases, low permeability (V_T = 0.01 m/s)", "tab:blue",
         {"solid": "-", "fluid": "--"}),
        ("dam_break_two_phase_high_permeability", "two phases, high permeability (V_T = 0.75 m/s)", "tab:red",
         {"solid": "-", "fluid": "--"}),
    ]
    for name, label, color, styles in cases:
        t, fr = fronts(name)
        for key, x in fr.items():
            lab = label if key == "mixture" else f"{label}: {key}"
            ax.plot(t, x, styles[key], color=color, lw=1.8, label=lab)
            print(f"{name:40s} {key:7s} front at {t[-1]:.1f} s: {x[-1]:.2f} m")
    ax.axhline(15.0, color="0.7", lw=0.8, ls=":")
    ax.text(1.6, 14.3, "dam (x = 15 m)", color="0.4", fontsize=8)
    for y, lab in ((28.0, "thesis one phase 28 m"), (31.0, "thesis low 31 m"), (36.0, "thesis high 36 m")):
        ax.plot([2.0], [y], marker="<", color="0.3", ms=6)
        ax.text(1.97, y + 0.4, lab, ha="right", fontsize=7, color="0.3")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("front position from the upstream end (m)")
    ax.set_title("Dam break on a horizontal channel: front positions (cf. thesis Figure 5-5)")
    ax.set_xlim(0, 2.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    fig.savefig(OUT, dpi=150)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
