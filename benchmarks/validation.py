"""The thesis's flume cases (thesis 5.3) run as the thesis runs them, measured against its numbers,
and the real cases' stand-ins (Yu Tung Road 5.4, Johnsons Landing 5.5).

    PYTHONPATH=$PWD python3 benchmarks/validation.py            # full resolution (the files' node count)
    PYTHONPATH=$PWD python3 benchmarks/validation.py --nodes 120
    PYTHONPATH=$PWD python3 benchmarks/validation.py --real-cases   # only the real cases' section

Runs ``scenarios/trondheim_flume_{rack,plate,none}_thesis.toml`` (1D, two phases, SPH-FD, RK4 +
FTCS) and the shipped 2D files ``trondheim_flume_{rack,plate,none}.toml``, and writes

* ``docs/validation.md``: the flume rows (case, quantity, thesis value with its section or
  figure, observed value, engine value, bound, the test that asserts it);
* ``docs/validation_flume_{rack,plate,none}.png``: the front position against time and the p_rel
  of the solid nodes at the rack (or where the rack would be), beside the thesis's numbers;
* ``benchmarks/results/validation_flume.json``: every measured number, with the machine and
  the thread count (timings on a shared machine are indicative only).

``run_flume`` is also what ``tests/thesis/test_trondheim_flume_thesis.py`` measures with.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine import api
from engine.config import load_scenario
from engine.outputs import Recorder
from engine.scene import build_scene
from engine.solver import simulate

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
CASES = ("rack", "plate", "none")
# thesis 5.3: its own 1D simulation (Figure 5-13 labels D = 1.571 / 4 / 4.24) and the observed runouts (5.3.2)
THESIS_D = {"rack": 1.571, "plate": 4.0, "none": 4.24}
OBSERVED_D = {"rack": 1.61, "plate": 2.08, "none": 2.86}
RACK = (4.7, 5.3)  # the thesis files' rack and plate (x, m): see the scenario files
SLOPE_BREAK = 6.0
ARRIVAL_X = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)


@dataclass
class FlumeRun:
    case: str
    runout_m: float
    stop_reason: str
    t_end: float
    n_nodes: int
    wall_s: float
    p_total_start_pa: float  # largest basal total pore pressure at t = 0 (rho_w g_n h + excess)
    arrival_s: dict  # x (m) -> first time the (gridded) front passes it
    rows: list  # the recorder's time series
    edge_p_rel: float  # p_rel of the solid nodes within 0.1 m upstream of the rack's edge as the front reaches it
    edge_t: float
    mean_p_rel_edge: float  # mean p_rel of every solid node then
    mean_p_rel_break: float  # ... when the front reaches the slope break
    break_t: float
    rack_p_rel: float  # mean p_rel of the solid nodes over the rack, over the crossing
    tracks: dict = field(default_factory=dict)  # node -> (t, x, p_rel, h_mix) every few steps
    front_t: list = field(default_factory=list)
    front_x: list = field(default_factory=list)
    crossing_p_rel: float = float("nan")  # volume-weighted mean p_rel of the solid nodes as each reaches the rack's edge


class _Probe:
    """Every time step: the solid nodes' basal p_rel (eq. 5.3, over the mixture depth as the
    engine reports it), the front of the solid nodes, and a few nodes' paths."""

    def __init__(self, rec, phys, threshold, rack, track):
        self.rec, self.phys, self.thr, self.rack = rec, phys, threshold, rack
        self.track = track
        self.tracks = {int(i): ([], [], [], []) for i in track}
        self.p_total0 = None
        self.edge = None  # (t, p_rel at the edge, mean p_rel)
        self.brk = None
        self.over = []  # (p_rel, vol) sums of nodes over the rack
        self.k = 0
        self.every = 5
        self.front_t, self.front_x = [], []
        self.crossed = None  # per node: basal p_rel as it first reaches the rack's upstream edge

    def step(self, P, rhs0, t):
        self.rec.step(P, rhs0, t)
        ph = self.phys
        solid = P.active & ((P.phase == 0) if P.phase is not None else True)
        hmix = rhs0.H_mix * rhs0.cos
        gh = rhs0.gn * hmix
        ok = solid & (gh > 0) & (hmix > 1e-9)
        p_rel = np.where(ok, P.pb / np.where(ok, gh, 1.0) / ph.rho_b, 0.0)
        if self.p_total0 is None:
            self.p_total0 = float((ph.rho_w * gh + P.pb)[ok].max())
        deep = ok & (hmix > self.thr)
        xs = P.x[:, 0]
        fx = float(xs[deep].max()) if deep.any() else float("nan")
        vol = P.vol
        mean_all = float((vol[ok] * p_rel[ok]).sum() / vol[ok].sum()) if ok.any() else float("nan")
        if self.crossed is None:
            self.crossed = np.full(P.n, np.nan)
        new = deep & np.isnan(self.crossed) & (xs >= self.rack[0])
        self.crossed[new] = p_rel[new]
        if self.edge is None and fx >= self.rack[0]:
            m = deep & (xs >= self.rack[0] - 0.1) & (xs <= self.rack[0])
            self.edge = (t, float(np.mean(p_rel[m])) if m.any() else float("nan"), mean_all)
        if self.brk is None and fx >= SLOPE_BREAK:
            self.brk = (t, mean_all)
        m = ok & (xs >= self.rack[0]) & (xs <= self.rack[1])
        if m.any():
            self.over.append(((vol[m] * p_rel[m]).sum(), vol[m].sum()))
        if self.k % self.every == 0:
            self.front_t.append(t)
            self.front_x.append(fx)
            for i in self.track:
                tt, xx, pp, hh = self.tracks[int(i)]
                tt.append(t)
                xx.append(float(xs[i]))
                pp.append(float(p_rel[i]))
                hh.append(float(hmix[i]))
        self.k += 1

    def __call__(self, snap):
        self.rec(snap)


def run_flume(path: Path, nodes: int | None = None, rack=RACK, end_time: float | None = None) -> FlumeRun:
    """Run one flume scenario (1D or 2D) and measure it. ``nodes``: release nodes per phase."""
    scn = load_scenario(path)
    if nodes is not None:
        scn.numerics.particles = nodes
    if end_time is not None:
        scn.scenario.end_time = end_time
    scene = build_scene(scn, path.parent)
    phys, num, P, choice = api.prepare(scn, scene)
    dim = scn.scenario.dimension
    rec = Recorder(scene.terrain, dim, num.kernel_id, scene.origin, scn.report.front_threshold, phys.rho_b,
                   scn.terrain.kind is not None, kernel_scale=num.kernel_scale,
                   smoothing_factor=scn.numerics.smoothing_factor)
    solid = np.nonzero(P.phase == 0)[0] if P.phase is not None else np.arange(P.n)
    order = solid[np.argsort(P.x[solid, 0])]
    track = order[[len(order) // 2, (9 * len(order)) // 10, len(order) - 1]] if dim == 1 else order[:0]
    probe = _Probe(rec, phys, scn.report.front_threshold, rack, track)
    t0 = time.perf_counter()
    res = simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval,
                   on_output=probe)
    wall = time.perf_counter() - t0
    s = api.summary_of(scn, scene, rec, res, choice)
    arrival = {}
    for x in ARRIVAL_X:
        hit = [r["t"] for r in rec.rows if math.isfinite(r["front_x"]) and r["front_x"] >= x]
        arrival[x] = hit[0] if hit else None
    over = np.array(probe.over) if probe.over else np.zeros((1, 2))
    rack_p = float(over[:, 0].sum() / over[:, 1].sum()) if over[:, 1].sum() > 0 else float("nan")
    edge = probe.edge or (float("nan"),) * 3
    brk = probe.brk or (float("nan"),) * 2
    return FlumeRun(path.stem, float(s["runout_m"]), res.stop_reason, float(res.t), int(P.n), wall,
                    probe.p_total0, arrival, rec.rows, edge[1], edge[0], edge[2], brk[1], brk[0], rack_p,
                    {k: tuple(np.array(a) for a in v) for k, v in probe.tracks.items()}, probe.front_t,
                    probe.front_x, _crossing(probe.crossed, P.vol))


def _crossing(crossed, vol):
    if crossed is None:
        return float("nan")
    m = np.isfinite(crossed)
    return float((crossed[m] * vol[m]).sum() / vol[m].sum()) if m.any() else float("nan")


def recovery_after_rack(run: FlumeRun, rack=RACK, after: float = 0.25, c_v: float = 1.5e-6 * 1.0e6 / 9810.0,
                        rho_b: float = 1050.0, g: float = 9.81):
    """For each tracked node that crossed the rack: (its basal p_rel as it leaves the rack, its p_rel
    ``after`` s later, what the single shape function would give then, the node's depth as it
    leaves, the time lag). The single shape function (quarter cosine, eq. 4.63) is integrated
    along the node's own depth history from the same leaving value: ``d(dp_b)/dt = rho' g_n dh/dt
    - beta dp_b``, ``beta = pi^2 c_v / (4 h^2)``, exactly over each sample interval."""
    out = {}
    gn = g * math.cos(math.radians(17.0))
    for i, (t, x, p, h) in run.tracks.items():
        past = np.nonzero(x > rack[1])[0]
        if past.size == 0 or not (x[: past[0]] >= rack[0]).any():
            continue
        k = past[0]
        j = min(int(np.searchsorted(t, t[k] + after)), len(t) - 1)
        pb = p[k] * rho_b * gn * h[k]
        for m in range(k + 1, j + 1):
            beta = math.pi**2 * c_v / (4.0 * max(h[m], 1e-9) ** 2)
            pb = (pb + rho_b * gn * (h[m] - h[m - 1])) * math.exp(-beta * (t[m] - t[m - 1]))
        cos = pb / (rho_b * gn * max(h[j], 1e-9))
        out[i] = (float(p[k]), float(p[j]), float(cos), float(h[k]), float(t[j] - t[k]))
    return out


def replay_column(run: FlumeRun, node: int, times=(0.5, 1.0, 2.0), c_v: float = 1.5e-6 * 1.0e6 / 9810.0,
                  nz: int = 20, rho_b: float = 1050.0, rho_w: float = 1000.0, g: float = 9.81):
    """One FD column (engine.fd_column, FTCS, impermeable base) driven by a tracked node's own
    mixture-depth history from the cosine start: [(t, x, h, engine p_rel, replayed p_rel)]. Where
    they agree, the engine's drainage is eq. 4.53 on that depth history and nothing else."""
    from engine import fd_column as fd

    t, x, p, h = run.tracks[node]
    zeta = np.linspace(0.0, 1.0, nz)
    gn0 = g * math.cos(math.radians(17.0 if x[0] < SLOPE_BREAK else 2.0))
    col = (p[0] * rho_b * gn0 * h[0] * np.cos(0.5 * np.pi * zeta))[None, :].copy()
    col[0, -1] = 0.0
    out = np.empty_like(col)
    one = np.ones(1)
    rep = [p[0]]
    for k in range(1, len(t)):
        gn = g * math.cos(math.radians(17.0 if x[k] < SLOPE_BREAK else 2.0))
        fd.fd_step(col, h[k - 1] * one, h[k] * one, 0.4 * one, 0.4 * one, c_v * one, 1e6 * one, rho_b * gn * one,
                   rho_w * gn * one, np.zeros(1, np.bool_), t[k] - t[k - 1], fd.FTCS, 0.5, out)
        col, out = out, col
        rep.append(col[0, 0] / (rho_b * gn * max(h[k], 1e-12)))
    res = []
    for tt in times:
        k = int(np.argmin(np.abs(t - tt)))
        res.append((float(t[k]), float(x[k]), float(h[k]), float(p[k]), float(rep[k])))
    return res


# --------------------------------------------------------------------------- report
def _fmt(v, nd=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}f}"


def _figure(run: FlumeRun, case: str, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a1.plot(run.front_t, run.front_x, "k-", label="engine: front of the solid nodes")
    for x0 in (RACK[0], RACK[1]):
        a1.axhline(x0, color="r" if case == "rack" else "gray", lw=0.7, ls="--")
    a1.axhline(SLOPE_BREAK, color="b", lw=0.7, ls=":", label="slope break (x = 6 m)")
    a1.axhline(SLOPE_BREAK + THESIS_D[case], color="g", lw=1.0,
               label=f"thesis's simulated runout D = {THESIS_D[case]} m (Fig. 5-13)")
    a1.axhline(SLOPE_BREAK + OBSERVED_D[case], color="m", lw=1.0, ls="-.",
               label=f"observed runout {OBSERVED_D[case]} m (5.3.2)")
    a1.set_xlabel("t (s)")
    a1.set_ylabel("front x (m)")
    a1.set_title(f"{case}: front position; engine runout {run.runout_m:.2f} m from x = 6 m")
    a1.legend(fontsize=7, loc="lower right")
    for i, (_t, x, p, _) in run.tracks.items():
        a2.plot(x, p, lw=1.0, label=f"solid node {i}")
    a2.axvspan(RACK[0], RACK[1], color="r" if case == "rack" else "gray", alpha=0.15,
               label="rack" if case == "rack" else "plate" if case == "plate" else "rack's place (none here)")
    a2.axhline(-1000.0 / 1050.0, color="gray", ls=":", label="eq. 5.4: -0.95 over the drained rack")
    a2.axhline(0.8, color="g", ls="--", lw=0.8, label="0.8: 'persisted ... until the rack' (5.3.4)")
    a2.axhline(1.0, color="k", lw=0.5)
    a2.set_xlabel("node x (m)")
    a2.set_ylabel("basal p_rel (eq. 5.3)")
    a2.set_title(f"basal p_rel along three nodes' paths; at the rack's edge {run.edge_p_rel:.2f}")
    top = max([1.3] + [float(np.nanmax(p)) + 0.1 for (_, _, p, _) in run.tracks.values() if len(p)])
    a2.set_ylim(-1.1, min(top, 3.0))
    a2.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


# --------------------------------------------------------------------------- the real cases (5.4, 5.5)
# thesis 5.5.3 (Johnsons Landing, its GeoFlow_SPH run with the channel obstruction; Figure 5-23's
# text): computed deposits per zone; 5.5.2: Nicol et al.'s estimate; velocities 25-35 m/s (5.5.3,
# Figure 5-24: "estimated to be between 25 - 35 m/s as the flow travelled down on to the bench")
JL_ZONES = {"1": ("upper channel", 148_500.0, 140_000.0), "2": ("mid channel", 84_000.0, 55_000.0),
            "3": ("bench", 135_000.0, 169_000.0)}
JL_SPEED = (25.0, 35.0)
# thesis 5.4 (Yu Tung Road, Figures 5-18 and 5-19): front speed (m/s) at t (s), and the front's
# distance (m) where the text gives it; runout 450 m (observed 510 m)
YT_FRONT = {4.0: (12.0, 100.0), 13.0: (17.0, 350.0), 23.0: (11.0, None)}
YT_RUNOUT, YT_OBSERVED = 450.0, 510.0
YT_RELEASE = (835010.0, 835050.0)  # x of the release's top and downslope edge (make_standins.py: 10-50 m)
MID_LENGTH = 500.0  # m, the stand-in's mid channel (make_standins.py L2)
REAL_TEST = "tests/thesis/test_real_cases.py"
REAL_JSON = ROOT / "benchmarks" / "results" / "validation_real_cases.json"
REAL_START, REAL_END = "<!-- real cases: generated by benchmarks/validation.py --real-cases -->", \
    "<!-- /real cases -->"


def run_real(path: Path, changes: dict | None = None, fidelity: str | None = None) -> dict:
    """One run of a real-case stand-in (``changes``: dotted key -> value): its summary (with the
    zones report where the file names report.zones) and time series, and the front speed at each
    output time as the centred difference of the front's straight-line distance from the
    runout origin over the neighbouring outputs."""
    from engine.config import read_toml, set_dotted

    d = read_toml(path)
    for k, v in (changes or {}).items():
        set_dotted(d, k, v)
    if fidelity is not None:
        set_dotted(d, "numerics.fidelity", fidelity)
    scn = load_scenario(d)
    t0 = time.perf_counter()
    sink = _ZoneArrival(scn.report.front_threshold)
    scene, rec, res, choice = api.simulate_scenario(scn, path.parent, sink=sink)
    s = api.summary_of(scn, scene, rec, res, choice)
    wall = time.perf_counter() - t0
    t = np.array([r["t"] for r in rec.rows])

    def rate(a):
        v = np.full(t.shape, np.nan)
        if t.size >= 3:
            v[1:-1] = (a[2:] - a[:-2]) / (t[2:] - t[:-2])
        return v

    fd = np.array([r["front_distance"] for r in rec.rows])
    fx = np.array([r["front_x"] for r in rec.rows])
    arrival = {}
    if scene.zones is not None:
        for k in np.unique(scene.zones[scene.zones > 0]):
            hit = [tt for tt, wet in sink.reached if (wet & (scene.zones == k)).any()]
            arrival[str(int(k))] = hit[0] if hit else None
    return {"file": path.name, "changes": changes or {}, "fidelity": scn.numerics.fidelity, "n_nodes": int(res.particles.n),
            "spacing_m": scene.spacing, "runout_m": s["runout_m"], "zones": s.get("zones"), "zone_arrival_s": arrival,
            "volume_initial_m3": s["volume_initial_m3"], "volume_final_m3": s["volume_final_m3"],
            "volume_left_domain_m3": s["volume_left_domain_m3"],
            "volume_eroded_m3": s["volume_eroded_m3"], "stopped_at_s": s["stopped_at_s"], "stop_reason": s["stop_reason"],
            "t": t.tolist(), "front_distance_m": fd.tolist(), "front_speed_ms": rate(fd).tolist(),
            "front_x_m": fx.tolist(), "front_x_speed_ms": rate(fx).tolist(),
            "mean_speed_ms": [r["mean_speed"] for r in rec.rows], "max_speed_ms": [r["max_speed"] for r in rec.rows],
            "wall_s": wall, "model": s["model"]}


class _ZoneArrival:
    """A frame sink (engine/outputs.py) that keeps, per output time, only where the gridded
    depth reaches the front threshold."""

    def __init__(self, threshold: float):
        self.threshold, self.reached = threshold, []

    def start(self, ter, dim):
        pass

    def frame(self, t, grids, profile=None, tiles=None):
        self.reached.append((t, grids["depth"] >= self.threshold))

    def close(self):
        pass


def _at(run: dict, key: str, t: float) -> float:
    ts = np.array(run["t"])
    k = int(np.argmin(np.abs(ts - t)))
    return float(run[key][k]) if abs(ts[k] - t) < 1e-6 + 0.51 * (ts[1] - ts[0]) else float("nan")


# (label, file, changes): the runs of the real-case rows; the first of each file is the file as shipped
REAL_RUNS = [
    ("johnsons", "johnsons_landing_like_thesis.toml", {}),
    ("johnsons, no obstruction", "johnsons_landing_like_thesis.toml", {"zones.walls": []}),
    ("johnsons, one phase (shipped file)", "johnsons_landing_like.toml", {}),
    # the obstruction's width is not in the thesis: the wall twice as long, 40 m up either bank
    ("johnsons, wall 160 m", "johnsons_landing_like_thesis.toml",
     {"zones.walls": [{"from": [506000.0, 5559670.0], "to": [506000.0, 5559830.0]}]}),
    ("yu_tung", "yu_tung_road_like.toml", {}),
    ("yu_tung, phi_B 45 deg", "yu_tung_road_like.toml", {"model.rheology.phi_deg": 45.0}),
]


def real_cases(fidelity: str | None = None) -> dict:
    out = {}
    for label, f, ch in REAL_RUNS:
        out[label] = run_real(SCEN / f, ch, fidelity)
        print(label, "runout", round(out[label]["runout_m"], 1), "wall", round(out[label]["wall_s"], 1), flush=True)
    return out


def jl_mid_speed(run: dict) -> float:
    """The front's mean speed down the mid channel: its length (MID_LENGTH, the stand-in's
    500 m, scenarios/data/make_standins.py) over the time between the first output at which the
    flow reaches the mid channel (zone 2) and the first at which it reaches the bench (zone 3)."""
    a, b = run["zone_arrival_s"].get("2"), run["zone_arrival_s"].get("3")
    return MID_LENGTH / (b - a) if a is not None and b is not None and b > a else float("nan")


def _yt_x(run: dict, t: float, edge: float) -> float:
    """The front's advance (m) at ``t`` beyond x = ``edge`` of the release (the DTM's own x)."""
    return _at(run, "front_x_m", t) - edge


def yt_thesis_mean_speed() -> float:
    """The thesis's own front positions (100 m at 4 s, 350 m at 13 s, 5.4.3) as a mean speed:
    27.8 m/s, where its quoted speeds at those times are 12 and 17 m/s."""
    (t0, (_, x0)), (t1, (_, x1)) = [(t, v) for t, v in YT_FRONT.items() if v[1] is not None]
    return (x1 - x0) / (t1 - t0)


def yt_mean_front_speed(run: dict, t0: float = 4.0, t1: float = 13.0) -> float:
    """The engine's front advance (largest x reached, front_x) from ``t0`` to ``t1`` over the time."""
    return (_at(run, "front_x_m", t1) - _at(run, "front_x_m", t0)) / (t1 - t0)


def real_rows(runs: dict) -> list[tuple]:
    rows = []
    jl = runs.get("johnsons")
    others = [(lab, runs[lab]) for lab in ("johnsons, wall 160 m", "johnsons, no obstruction",
                                           "johnsons, one phase (shipped file)") if lab in runs]
    if jl is not None:
        case = f"Johnsons Landing-like, thesis file ({jl['n_nodes']} nodes)"
        z = jl["zones"]["by_id"]
        for k, (name, thesis, observed) in JL_ZONES.items():
            got = z.get(k, {}).get("deposit_volume_m3", float("nan"))
            more = "; ".join(f"{lab.split(', ', 1)[1]}: {r['zones']['by_id'].get(k, {}).get('deposit_volume_m3', 0.0):,.0f}"
                             for lab, r in others)
            ok = abs(got - thesis) <= 0.3 * thesis
            rows.append((case, f"deposit in the {name} (zone {k}), m3", f"{thesis:,.0f} (5.5.3, Fig. 5-23)",
                         f"{observed:,.0f} (5.5.2, Nicol et al.)", f"{got:,.0f} ({more})", "within 30 %",
                         f"{REAL_TEST}::test_johnsons_zones" if ok else "not met: reported, not asserted"))
        tot = sum(v["deposit_volume_m3"] for v in z.values()) + jl["zones"]["outside"]["deposit_volume_m3"]
        rows.append((case, "zones + outside / deposit raster / nodes at the end (m3)", "-", "-",
                     f"{tot:,.0f} / {jl['zones']['deposit_volume_m3']:,.0f} / {jl['volume_final_m3']:,.0f} "
                     f"({jl['volume_left_domain_m3']:,.0f} left the DTM)", "sum exact; raster within 3 % of the nodes",
                     f"{REAL_TEST}::test_johnsons_zones_add_up (shipped file, screening)"))
        v_mid = jl_mid_speed(jl)
        more = "; ".join(f"{lab.split(', ', 1)[1]}: {jl_mid_speed(r):.1f}" for lab, r in others)
        ok = JL_SPEED[0] <= v_mid <= JL_SPEED[1]
        rows.append((case, "front's mean speed down the mid channel (500 m / time from reaching zone 2 to zone 3), m/s",
                     "25-35 ('as the flow travelled down on to the bench', 5.5.3)", "25-35 (super-elevation)",
                     f"{v_mid:.1f} ({more})", "within 25-35",
                     "met here, not asserted: a test of it would run this file at standard (~3 min); at "
                     "screening (10 m nodes) it reads 125 m/s (docs/validation-real-cases-reading.md)" if ok else "not met: reported, not asserted"))
        more = "; ".join(f"{lab.split(', ', 1)[1]}: {max(r['mean_speed_ms']):.1f}" for lab, r in others)
        rows.append((case, "peak of the volume-weighted mean speed (m/s)", "Fig. 5-24 (no number in the text)", "-",
                     f"{max(jl['mean_speed_ms']):.1f} ({more})", "measured", "-"))
    for label in ("yu_tung", "yu_tung, phi_B 45 deg"):
        yt = runs.get(label)
        if yt is None:
            continue
        sens = "45" in label
        case = f"Yu Tung Road-like ({yt['n_nodes']} nodes" + (", phi_B 45 deg: sensitivity)" if sens else ")")

        def asserted(ok, name, sens=sens):
            return "sensitivity, not asserted" if sens else f"{REAL_TEST}::{name}" if ok else "not met: reported, not asserted"

        for t, (v, x) in YT_FRONT.items():
            got = _at(yt, "front_x_speed_ms", t)
            ok = abs(got - v) <= 0.3 * v
            rows.append((case, f"front speed at {t:g} s (m/s)", f"~{v:g} (5.4.3, Fig. 5-19)", "-",
                         f"{got:.1f} (mean speed {_at(yt, 'mean_speed_ms', t):.1f})", "within 30 %",
                         asserted(ok, "test_yu_tung_front")))
            if x:
                lo, hi = _yt_x(yt, t, YT_RELEASE[1]), _yt_x(yt, t, YT_RELEASE[0])
                rows.append((case, f"front's distance from the source at {t:g} s (m): from the release's downslope "
                             "edge / its top (the text's 'source location' is either)", f"{x:g} (5.4.3)", "-",
                             f"{lo:.0f} / {hi:.0f}", "measured", "-"))
        v_thesis = yt_thesis_mean_speed()
        got = yt_mean_front_speed(yt)
        ok = abs(got - v_thesis) <= 0.15 * v_thesis
        rows.append((case, "front's mean speed from 4 to 13 s (m/s): its advance over the 9 s",
                     f"{v_thesis:.1f} (from its positions: 100 m at 4 s, 350 m at 13 s, 5.4.3)", "-",
                     f"{got:.1f}", "within 15 %", asserted(ok, "test_yu_tung_front_from_4_to_13_s")))
        ok = abs(yt["runout_m"] - YT_RUNOUT) <= 0.15 * YT_RUNOUT
        rows.append((case, "runout, straight line from the release's lowest node (m)", f"{YT_RUNOUT:g} (5.4.3)",
                     f"{YT_OBSERVED:g} (5.4.2)", f"{yt['runout_m']:.0f}", "within 15 %", asserted(ok, "test_yu_tung_runout")))
        rows.append((case, "volume released -> final (entrainment, m3)", "~3000 -> ~3400 (5.4.3)", "-",
                     f"{yt['volume_initial_m3']:.0f} -> {yt['volume_final_m3']:.0f}", "measured", "-"))
    return rows


def real_section(runs: dict) -> str:
    fid = {r["fidelity"] for r in runs.values()}
    head = (f"{REAL_START}\n## Johnsons Landing-like and Yu Tung Road-like (thesis 5.5, 5.4): the stand-in terrains\n\n"
            "Generated by `benchmarks/validation.py --real-cases` (do not edit by hand); the shipped files at "
            f"fidelity {', '.join(sorted(fid))}. The terrains are synthetic stand-ins "
            "(scenarios/data/make_standins.py): only the volumes, the parameters and (Yu Tung) the grid size come "
            "from the thesis, so their numbers measure the model on an invented geometry. Yu Tung's front is the "
            "largest x of the cells deeper than report.front_threshold (the channel runs along +x), its speed the "
            "centred difference over the neighbouring outputs (1 s apart); Johnsons' front speed down the mid "
            "channel is the 500 m of the stand-in's mid channel over the time between the first outputs (2 s apart) "
            "that reach zone 2 and zone 3, so it is resolved to about one output interval (500 m over 14, 16 or 18 s "
            "is 35.7, 31.2 or 27.8 m/s). The readings and what keeps each number off: the section after the table.\n\n"
            "| case | quantity | thesis (where) | observed | engine | bound | asserted by |\n|---|---|---|---|---|---|---|\n")
    body = "".join("| " + " | ".join(str(x) for x in row) + " |\n" for row in real_rows(runs))
    notes = REAL_NOTES_FILE.read_text() if REAL_NOTES_FILE.exists() else ""
    return (head + body + "\n![johnsons](validation_johnsons.png)\n\n![yu tung](validation_yu_tung.png)\n\n" + notes
            + REAL_END + "\n")


# the reading of the real cases' numbers, kept by hand (it cites them)
REAL_NOTES_FILE = ROOT / "docs" / "validation-real-cases-reading.md"


JL_LABEL = {"johnsons": "thesis file (two phases, wall)", "johnsons, no obstruction": "thesis file without the wall",
            "johnsons, one phase (shipped file)": "one phase, no wall (johnsons_landing_like.toml)",
            "johnsons, wall 160 m": "thesis file, wall 160 m (sensitivity)"}


def _real_figures(runs: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, ls in (("johnsons, one phase (shipped file)", ":"), ("johnsons, no obstruction", "--"), ("johnsons", "-")):
        r = runs.get(label)
        if r is None:
            continue
        name = JL_LABEL.get(label, label)
        a1.plot(r["t"], r["mean_speed_ms"], "k" + ls, label=f"{name}: mean speed")
        a1.plot(r["t"], r["front_speed_ms"], "b" + ls, lw=0.8, label=f"{name}: front speed")
    a1.axhspan(*JL_SPEED, color="g", alpha=0.15, label="thesis 25-35 m/s (5.5.3)")
    a1.set_xlabel("t (s)")
    a1.set_ylabel("speed (m/s)")
    a1.set_xlim(0, 80)
    a1.set_ylim(-5, 70)
    a1.legend(fontsize=7)
    a1.set_title("Johnsons Landing-like: speeds")
    names = [JL_ZONES[k][0] for k in JL_ZONES]
    xk = np.arange(len(names))
    a2.bar(xk - 0.24, [JL_ZONES[k][1] for k in JL_ZONES], 0.12, label="thesis's simulation (5.5.3)", color="g")
    a2.bar(xk - 0.12, [JL_ZONES[k][2] for k in JL_ZONES], 0.12, label="Nicol et al. estimate (5.5.2)", color="m")
    for off, label, c in ((0.0, "johnsons, one phase (shipped file)", "0.8"), (0.12, "johnsons, no obstruction", "0.5"),
                          (0.24, "johnsons", "k"), (0.36, "johnsons, wall 160 m", "c")):
        r = runs.get(label)
        if r is not None:
            a2.bar(xk + off, [r["zones"]["by_id"].get(k, {}).get("deposit_volume_m3", 0.0) for k in JL_ZONES], 0.12,
                   label=f"engine: {JL_LABEL.get(label, label)}", color=c)
    a2.set_xticks(xk, names)
    a2.set_ylabel("deposit (m3)")
    a2.legend(fontsize=7)
    a2.set_title("Johnsons Landing-like: deposit per zone")
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "validation_johnsons.png", dpi=100)
    plt.close(fig)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, ls in (("yu_tung", "-"), ("yu_tung, phi_B 45 deg", "--")):
        r = runs.get(label)
        if r is None:
            continue
        a1.plot(r["t"], r["front_x_speed_ms"], "k" + ls, label=f"engine: {label}, front")
        a1.plot(r["t"], r["mean_speed_ms"], "b" + ls, lw=0.8, label=f"engine: {label}, mean speed")
        a2.plot(r["t"], np.array(r["front_x_m"]) - YT_RELEASE[1], "k" + ls,
                label=f"engine: {label}, from the release's downslope edge")
    a1.plot(list(YT_FRONT), [v for v, _ in YT_FRONT.values()], "go", label="thesis (5.4.3, Fig. 5-19)")
    a2.plot([t for t, (_, x) in YT_FRONT.items() if x], [x for _, x in YT_FRONT.values() if x], "go",
            label="thesis, from the source (5.4.3)")
    a2.axhline(YT_RUNOUT, color="g", lw=0.8, label="thesis runout 450 m")
    a2.axhline(YT_OBSERVED, color="m", lw=0.8, ls="-.", label="observed 510 m")
    for a, yl in ((a1, "front speed (m/s)"), (a2, "front distance (m)")):
        a.set_xlabel("t (s)")
        a.set_ylabel(yl)
        a.set_xlim(0, 60)
        a.legend(fontsize=7)
    a1.set_title("Yu Tung Road-like: front speed")
    a2.set_title("Yu Tung Road-like: front position")
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "validation_yu_tung.png", dpi=100)
    plt.close(fig)


def write_real(runs: dict) -> None:
    """The real-case section into docs/validation.md (replacing the one there), its figures and
    benchmarks/results/validation_real_cases.json."""
    _real_figures(runs)
    md = ROOT / "docs" / "validation.md"
    text = md.read_text() if md.exists() else ""
    a, b = text.find(REAL_START), text.find(REAL_END)
    sec = real_section(runs)
    if a >= 0 and b > a:
        text = text[:a] + sec + text[b + len(REAL_END) + 1:]
    else:
        cut = text.find("\n## Reading")
        cut = cut + 1 if cut >= 0 else -1
        text = text[:cut] + sec + "\n" + text[cut:] if cut >= 0 else text + "\n" + sec
    md.write_text(text)
    res = {"machine": platform.node(), "cpu": platform.processor() or platform.machine(),
           "threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
           "note": "wall times on a shared, loaded 2-core machine: indicative only", "runs": runs}
    REAL_JSON.write_text(json.dumps(api.clean_json(res), indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=None, help="release nodes per phase (default: the files')")
    ap.add_argument("--skip-2d", action="store_true", help="leave the 2D files out")
    ap.add_argument("--nodes-sens", type=int, default=120, help="release nodes per phase of the sensitivity runs")
    ap.add_argument("--notes-only", action="store_true",
                    help="only replace the reading at the end of docs/validation.md with docs/validation-flume-reading.md")
    ap.add_argument("--real-cases", action="store_true",
                    help="only run the Johnsons Landing-like and Yu Tung-like rows and replace their section of docs/validation.md")
    ap.add_argument("--real-fidelity", default=None, help="fidelity of the real-case runs (default: the files')")
    ap.add_argument("--real-from-json", action="store_true",
                    help="rebuild the real cases' section and figures from benchmarks/results/validation_real_cases.json (no run)")
    a = ap.parse_args(argv)
    if a.real_from_json:
        write_real(json.loads(REAL_JSON.read_text())["runs"])
        return
    if a.real_cases:
        write_real(real_cases(a.real_fidelity))
        return
    if a.notes_only:
        md = ROOT / "docs" / "validation.md"
        text = md.read_text()
        cut = text.find("\n## Reading")  # at a line start: the real cases' "### Reading" is not it
        md.write_text((text[:cut + 1] if cut >= 0 else text + "\n") + NOTES_FILE.read_text())
        return
    runs = {c: run_flume(SCEN / f"trondheim_flume_{c}_thesis.toml", a.nodes) for c in CASES}
    for c, r in runs.items():
        print(c, "runout", round(r.runout_m, 3), "edge p_rel", _fmt(r.edge_p_rel), "wall", round(r.wall_s, 1),
              flush=True)
    runs2d = {} if a.skip_2d else {c: run_flume(SCEN / f"trondheim_flume_{c}.toml", None, rack=(5.2, 5.8))
                                   for c in CASES}
    for c, r in runs.items():
        _figure(r, c, ROOT / "docs" / f"validation_flume_{c}.png")
    sens = sensitivities(a.nodes_sens)
    mid = list(runs["none"].tracks)[0]
    rep = replay_column(runs["none"], mid)
    write_markdown(runs, runs2d, a.nodes, sens, a.nodes_sens, rep)
    res = {"machine": platform.node(), "cpu": platform.processor() or platform.machine(),
           "threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
           "note": "wall times on a shared, loaded 2-core machine: indicative only",
           "cases": {c: {"runout_m": r.runout_m, "p_total_start_pa": r.p_total_start_pa,
                         "arrival_s": {str(k): v for k, v in r.arrival_s.items()}, "edge_p_rel": r.edge_p_rel,
                         "mean_p_rel_edge": r.mean_p_rel_edge, "mean_p_rel_break": r.mean_p_rel_break,
                         "rack_p_rel": r.rack_p_rel, "crossing_p_rel": r.crossing_p_rel, "recovery": {str(k): v for k, v in recovery_after_rack(r).items()},
                         "stop_reason": r.stop_reason, "t_end": r.t_end, "nodes": r.n_nodes, "wall_s": r.wall_s}
                     for c, r in runs.items()},
           "cases_2d": {c: {"runout_m": r.runout_m, "nodes": r.n_nodes, "wall_s": r.wall_s} for c, r in runs2d.items()},
           "sensitivities": sens, "replay_none_middle_node": rep}
    (ROOT / "benchmarks" / "results" / "validation_flume.json").write_text(json.dumps(res, indent=2))
    write_real(real_cases(a.real_fidelity))


TEST = "tests/thesis/test_trondheim_flume_thesis.py"

# (label, case, changes to the thesis file): what the thesis leaves open or what would change the result
SENSITIVITY = [
    ("as the file", "none", {}),
    ("linear start (p_rel = 1 at every depth)", "none", {"initial_profile": "linear"}),
    ("c_v / 10 = 1.53e-5 m2/s", "none", {"c_v": 1.53e-5}),
    ("c_v = 0 (no consolidation)", "none", {"c_v": 0.0}),
    ("c_v = 0 (no consolidation)", "rack", {"c_v": 0.0}),
    ("Manning n = 0.001", "rack", {"n": 0.001}),
]


def sensitivities(nodes):
    """Runout and mean p_rel at the slope break of modified copies of the thesis files."""
    import tempfile
    import tomllib

    import tomli_w

    out = []
    for label, case, ch in SENSITIVITY:
        d = tomllib.loads(_path_text(case))
        pp = d["model"]["pore_pressure"]
        if "initial_profile" in ch:
            pp["initial_profile"] = ch["initial_profile"]
        if "c_v" in ch:
            pp["c_v"] = ch["c_v"]
        if "n" in ch:
            d["model"]["fluid_rheology"]["n"] = ch["n"]
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / f"trondheim_flume_{case}_thesis.toml"
            p.write_text(tomli_w.dumps(d))
            r = run_flume(p, nodes)
        out.append({"label": label, "case": case, "runout_m": r.runout_m, "crossing_p_rel": r.crossing_p_rel,
                    "mean_p_rel_break": r.mean_p_rel_break, "arrival_6m_s": r.arrival_s[6.0]})
        print("sensitivity", label, case, round(r.runout_m, 3), flush=True)
    return out


def _path_text(case):
    return (SCEN / f"trondheim_flume_{case}_thesis.toml").read_text()


def write_markdown(runs, runs2d, nodes, sens=(), nodes_sens=None, rep=()):
    rows = []
    for c in CASES:
        r = runs[c]
        lo, hi = 0.85 * THESIS_D[c], 1.15 * THESIS_D[c]
        ok = lo <= r.runout_m <= hi
        rows.append((f"flume {c} (1D)", "runout from x = 6 m (m)", f"{THESIS_D[c]} (Fig. 5-13)", f"{OBSERVED_D[c]} (5.3.2)",
                     _fmt(r.runout_m), "within 15 %", f"{TEST}::test_runouts" if ok else "not met: reported, not asserted"))
    r = runs["none"]
    rows.append(("flume (1D, all three)", "basal total pore pressure at the start (kPa)", "4 (eq. 5.1, Fig. 5-11a)",
                 "-", _fmt(runs["rack"].p_total_start_pa / 1e3, 2), "within 10 %", f"{TEST}::test_start_pressure"))
    rows.append(("flume rack (1D)", "rack shortest", "1.571 < 4 < 4.24 (Fig. 5-13)", "1.61 < 2.08 < 2.86",
                 " < ".join(_fmt(runs[c].runout_m, 2) for c in ("rack", "plate", "none")), "rack < 0.9 x the others",
                 f"{TEST}::test_rack_shortest"))
    r = runs["rack"]
    rows.append(("flume rack (1D)", "basal p_rel of the solid nodes within 0.1 m upstream of the rack (x = 4.6-4.7 m) as the front gets there",
                 ">= 0.8 ('persisted ... until the rack', 5.3.4)", "-", f"{_fmt(r.edge_p_rel)} at {_fmt(r.edge_t, 2)} s",
                 ">= 0.8", f"{TEST}::test_pore_pressure_at_the_rack" if r.edge_p_rel >= 0.8 else "not met: reported, not asserted"))
    rows.append(("flume rack (1D)", "mean basal p_rel of all solid nodes as the front gets to x = 4.7 m", "-", "-",
                 _fmt(r.mean_p_rel_edge), "measured", "-"))
    for c in CASES:
        r = runs[c]
        rows.append((f"flume {c} (1D)", "basal p_rel of the solid nodes (deeper than 2 mm) as each reaches x = 4.7 m, volume-weighted",
                     "-", "-", _fmt(r.crossing_p_rel), "measured", "-"))
    for c in CASES:
        r = runs[c]
        rows.append((f"flume {c} (1D)", "mean p_rel (solid nodes) when the front reaches x = 4.7 m / x = 6 m", "-", "-",
                     f"{_fmt(r.mean_p_rel_edge)} / {_fmt(r.mean_p_rel_break)} (at {_fmt(r.edge_t, 2)} / {_fmt(r.break_t, 2)} s)",
                     "measured", "-"))
        rows.append((f"flume {c} (1D)", "front arrival at x = 2 / 4 / 6 / 8 m (s)",
                     "rack: fits the lab; plate, none: faster than the lab (5.3.4)", "not given",
                     " / ".join(_fmt(r.arrival_s[x], 2) for x in (2.0, 4.0, 6.0, 8.0)), "measured", "-"))
    r = runs["rack"]
    rows.append(("flume rack (1D)", "mean basal p_rel of the solid nodes over the rack", "-0.95 (eq. 5.4)", "-",
                 _fmt(r.rack_p_rel), "measured", "-"))
    rec = recovery_after_rack(r)
    if rec:
        s = "; ".join(f"node {i} (h {100 * hh:.1f} cm): {_fmt(a, 2)} -> {_fmt(b, 2)} (single shape function "
                      f"{_fmt(c, 2)})" for i, (a, b, c, hh, d) in rec.items())
        rows.append(("flume rack (1D)", "basal p_rel of a node leaving the rack -> 0.25 s later",
                     "recovers from the body's excess (5.3.3)", "-", s,
                     "nodes >= 1 cm deep: 0.2 above both",
                     f"{TEST}::test_node_recovers_past_the_rack"))
    for c, r2 in runs2d.items():
        rows.append((f"flume {c} (2D, shipped file)", "runout from x = 6 m (m)", "- (the thesis runs 1D)",
                     f"{OBSERVED_D[c]} (5.3.2)", _fmt(r2.runout_m), "not bounded (issue 21)", "-"))
    head = ("# Validation against the thesis's chapter 5: the Trondheim flume\n\n"
            "Generated by `benchmarks/validation.py` (do not edit by hand). "
            f"1D thesis files at {'their own node count' if nodes is None else f'{nodes} release nodes per phase'}; "
            "2D files at their own node count. Targets of issue 21 item 1. The thesis's own simulation is "
            "its 1D GeoFlow_SPH run; the observed values are Yifru's laboratory runs (thesis 5.3.2).\n\n"
            "| case | quantity | thesis (where) | observed | engine | bound | asserted by |\n"
            "|---|---|---|---|---|---|---|\n")
    body = "".join("| " + " | ".join(str(x) for x in row) + " |\n" for row in rows)
    figs = "\n" + "".join(f"![{c}](validation_flume_{c}.png)\n\n" for c in CASES)
    st = ""
    if sens:
        st = (f"\n## Sensitivities (1D thesis files changed in one thing, {nodes_sens} release nodes per phase)\n\n"
              "| change | case | runout (m) | p_rel as the nodes reach x = 4.7 m | mean p_rel, front at x = 6 m | front at x = 6 m (s) |\n"
              "|---|---|---|---|---|---|\n")
        st += "".join(f"| {s['label']} | {s['case']} | {_fmt(s['runout_m'])} | {_fmt(s['crossing_p_rel'])} | "
                      f"{_fmt(s['mean_p_rel_break'])} | {_fmt(s['arrival_6m_s'], 2)} |\n" for s in sens)
    if rep:
        st += ("\n## The open channel's middle node: the engine's basal p_rel against one FD column replayed on its own depth\n\n"
               "| t (s) | x (m) | mixture depth (cm) | engine p_rel | replayed column p_rel |\n|---|---|---|---|---|\n")
        st += "".join(f"| {a:.2f} | {b:.2f} | {100 * c:.2f} | {d:.3f} | {e:.3f} |\n" for a, b, c, d, e in rep)
    notes = NOTES_FILE.read_text() if NOTES_FILE.exists() else ""
    (ROOT / "docs" / "validation.md").write_text(head + body + figs + st + "\n" + notes)


# The reading of the measured numbers, kept by hand beside the generated tables (it cites them).
NOTES_FILE = ROOT / "docs" / "validation-flume-reading.md"
NOTES = NOTES_FILE.read_text() if NOTES_FILE.exists() else ""


if __name__ == "__main__":
    main()
