"""Figures of the Trondheim flume cases (like the thesis's Figures 5-12 and 5-13).

    python docs/make_fig_trondheim.py      # writes docs/trondheim_deposits.png, docs/trondheim_pore_profiles.png

Runs the three shipped scenarios (two phases, as the thesis runs them) and their one-phase
variants (``*_one_phase.toml``); the deposit maps are the two-phase runs', the pore-pressure
profiles the FD columns (eq. 4.53) of the solid nodes before, over and after the rack while the
flow crosses it, over the mixture depth.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from engine import api  # noqa: E402
from engine.config import load_scenario  # noqa: E402
from engine.outputs import Recorder  # noqa: E402
from engine.scene import build_scene  # noqa: E402
from engine.solver import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OBS = {"none": 2.86, "plate": 2.08, "rack": 1.61}


def run(case, keep=False, suffix=""):
    scn = load_scenario(ROOT / "scenarios" / f"trondheim_flume_{case}{suffix}.toml")
    scene = build_scene(scn, ROOT / "scenarios")
    phys, num, P, choice = api.prepare(scn, scene)
    rec = Recorder(scene.terrain, 2, num.kernel_id, scene.origin, scn.report.front_threshold, phys.rho_b, True,
                   kernel_scale=num.kernel_scale, smoothing_factor=scn.numerics.smoothing_factor)
    cols = []

    class On:
        step = rec.step  # the peak rasters, every time step

        def __call__(self, s):
            rec(s)
            if keep and s["p_column"] is not None:
                solid = np.ones(s["x"].shape[0], bool) if s["phase"] is None else s["phase"] == 0
                cols.append((s["t"], s["x"][solid], s["hn_mix"][solid], s["p_column"][solid]))

    on_out = On()

    res = simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval,
                   on_output=on_out)
    return scene, rec, api.summary_of(scn, scene, rec, res, choice), cols, phys


def main():
    out = {c: run(c, keep=(c == "rack")) for c in ("none", "plate", "rack")}
    one = {c: run(c, suffix="_one_phase")[2]["runout_m"] for c in out}
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, c in zip(axes, out, strict=True):
        scene, rec, s, _, _ = out[c]
        x0, x1, y0, y1 = scene.terrain.extent()
        dep = np.where(rec.last["depth"] > 1e-3, rec.last["depth"], np.nan) * 100
        im = ax.imshow(dep, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", vmin=0, vmax=6, aspect="auto")
        ax.axvline(6.0, color="k", lw=0.8)
        if c != "none":
            ax.add_patch(plt.Rectangle((5.2, -0.15), 0.6, 0.3, fill=False, ec="r", lw=1.2))
        ax.set_title(f"{c}: runout {s['runout_m']:.2f} m from x = 6 m, two phases "
                     f"(one phase {one[c]:.2f} m; observed {OBS[c]:.2f} m)", fontsize=9)
        ax.set_ylabel("y (m)")
        ax.set_xlim(4.5, 10)
    axes[-1].set_xlabel("x (m)")
    fig.colorbar(im, ax=axes, label="deposit depth (cm)", shrink=0.8)
    fig.savefig(ROOT / "docs" / "trondheim_deposits.png", dpi=110)
    plt.close(fig)
    # pore-pressure profiles before, over and after the rack
    _, _, _, cols, phys = out["rack"]
    best = max(cols, key=lambda c: np.sum((c[1][:, 0] > 5.2) & (c[1][:, 0] < 5.8)))
    t, x, h, p = best
    zeta = np.linspace(0, 1, p.shape[1])
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for lab, (a, b) in {"before (4.8-5.1 m)": (4.8, 5.1), "over the rack (5.3-5.7 m)": (5.3, 5.7),
                        "after (6.0-6.5 m)": (6.0, 6.5)}.items():
        m = (x[:, 0] > a) & (x[:, 0] < b) & (h > 1e-3)
        if m.any():
            prof = np.mean(p[m] / (phys.rho_b * 9.81 * h[m, None]), axis=0)
            ax.plot(prof, zeta, label=lab)
    ax.axvline(-1000 / 1050, color="gray", ls=":", label="-rho_w/(rho-rho_w)")
    ax.set_xlabel("excess pore pressure / (rho' g h)")
    ax.set_ylabel("zeta = z / h")
    ax.set_title(f"SPH-FD columns at t = {t:.1f} s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "trondheim_pore_profiles.png", dpi=110)
    for c in out:
        s = out[c][2]
        print(c, round(s["runout_m"], 3), "one phase", round(one[c], 3))


if __name__ == "__main__":
    main()
