"""Particles -> grids, time series, front tracking and the summary (no file I/O here).

Grids are the nodes spread onto the DTM cells by ``engine.gridding`` (depth
``H(x) = sum_j M_j W``, normal ``h = H cos(theta)``, speed and pore pressure as volume-
weighted averages, each node over a support that covers the gap to its neighbours and at
least a cell). The peak rasters are maxima over every time step (the solver calls
``Recorder.step`` once per step): the depth everywhere, the speed where the depth reaches
``front_threshold``, the pore pressures where the cell is wet (depth above 0.1 mm).

The recorder keeps only what the end-of-run products need (maxima, the last grids, one small
time-series row per output time); the gridded frames and the 1D node profiles of every output
time go to an optional *frame sink* as they are made and are not kept here. A sink has
``start(terrain, dim)`` (called once, by the recorder's constructor), ``frame(t, grids,
profile, tiles)`` (once per output time; ``tiles`` says where the grids hold flow) and
``close()``: ``engine.io.SnapshotWriter`` streams them
into ``snapshots.nc``; ``CollectingSink`` keeps them in memory (tests, figures).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from engine.gridding import Gridder
from engine.terrain import Terrain


@njit(cache=True, nogil=True)
def step_fields(active, H, vol, hn, gl, H_mix, cos, pb, rho_b, act, gact, p_rel):
    """What ``Recorder.step`` grids of a step, in one pass into the given arrays: ``act`` the
    active nodes with depth, ``gact`` those of them with volume (the nodes gridded), ``p_rel``
    = p_b / (rho_b g cos h) of the mixture (eq. 5.3, as the snapshots; 0 where the normal depth
    is under 1e-9 m or there is no load, and everywhere when rho_b is 0). The same operations in
    the same order as the array expressions they replace, so the values are the same bits.
    Returns (any node gridded, any p_b nonzero, any p_rel nonzero)."""
    any_g = False
    any_pb = False
    any_pr = False
    for i in range(active.shape[0]):
        a = active[i] and H[i] > 0
        act[i] = a
        g = a and vol[i] > 0
        gact[i] = g
        any_g = any_g or g
        if pb[i] != 0.0:
            any_pb = True
        r = 0.0
        if rho_b > 0:
            hn_i = hn[i] if a else 0.0
            gh = gl[i] * (H_mix[i] * cos[i] if a else 0.0)
            if hn_i > 1e-9 and gh > 0:
                r = pb[i] / gh / rho_b
        p_rel[i] = r
        if r != 0.0:
            any_pr = True
    return any_g, any_pb, any_pr


class FrameSink:
    """Receives the recorder's frames; this one discards them (the protocol, see the module)."""

    def start(self, ter: Terrain, dim: int) -> None:
        """The grid (and its CRS) the frames are on, before the first frame."""

    def frame(self, t: float, grids: dict[str, np.ndarray], profile: dict | None = None, tiles=None) -> None:
        """One output time: the grids (south-up ``(ny, nx)`` arrays, keys as ``Recorder.last``),
        in 1D the node profile (``x``, ``hn``, ``speed``, ``pb``; ``p_column`` (n, nz) and
        ``phase`` or None), and ``tiles`` = (size, rows, columns): the ``size`` x ``size``-cell
        tiles outside which every grid is empty (0; NaN for ``porosity``), as
        ``engine.gridding.Gridder.tiles``; None: no such bound."""

    def close(self) -> None:
        """The run is over (or failed)."""


class CollectingSink(FrameSink):
    """Keeps every frame in memory: ``frames`` (``{"t", **grids}`` as float32) and ``profiles``
    (``{"t", "x", "hn", "speed", "pb", "p_column", "phase"}``). For tests and figures only:
    memory grows with the number of output times."""

    def __init__(self, grids: bool = True, profiles: bool = True):
        self.keep_grids = grids
        self.keep_profiles = profiles
        self.frames: list[dict] = []
        self.profiles: list[dict] = []

    def frame(self, t, grids, profile=None, tiles=None):
        if self.keep_grids:
            self.frames.append({"t": t, **{k: np.asarray(v, np.float32) for k, v in grids.items()}})
        if self.keep_profiles and profile is not None:
            self.profiles.append({"t": t, **profile})


# Runs of at least this many nodes grid their peak rasters beside the time loop where a core is
# free (``Recorder``): avaAlr (1643 nodes, 6116 steps) 34.9 -> 26.5 s; below it the hand-over
# costs more than it hides (Yu Tung-like at screening, 140 nodes: 0.9 -> 1.5 s; the incline, 320
# nodes: 1.3 -> 1.4 s; docs/accuracy-vs-cost.md).
OVERLAP_MIN_NODES = 1000

_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    """One thread, shared by the recorders of a process, that grids the peak rasters beside the
    time loop."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="runout-peaks")
    return _POOL


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class Recorder:
    """Accumulates what the output files need, from the solver's ``on_output`` snapshots.

    ``sink``: where each output time's grids and 1D node profile go (see the module); None
    keeps nothing of them, so memory does not grow with the number of output times.
    """

    def __init__(self, ter: Terrain, dim: int, kernel_id: int, origin, threshold: float,
                 rho_b: float, generated: bool, kernel_scale: float = 1.0, sink: FrameSink | None = None,
                 smoothing_factor: float = 1.3, overlap: bool | None = None):
        """``overlap``: grid the peak rasters of a step on a second thread while the time loop
        computes the next (the gridding kernels and the physics release the GIL); None: decided
        at the first step, where the process has a core beside the physics' threads and the run
        has at least ``OVERLAP_MIN_NODES`` nodes. The results are the same either way: the
        footprint the stop rule reads is the one through the step before, in both."""
        self.overlap = overlap
        self._pending = None  # the step being gridded on the second thread
        self._bufs = None  # the per-step arrays of ``step`` (two sets, ``_buffers``)
        self._turn = 0
        self._ones = None
        self._shown = 0  # the footprint through the step before the last ``step``
        self.kernel_scale = kernel_scale
        self.gridder = Gridder(ter, dim, kernel_id, kernel_scale, smoothing_factor)
        self.ter = ter
        self.dim = dim
        self.kernel_id = kernel_id
        self.origin = np.array(origin, dtype=np.float64)
        self.threshold = threshold
        self.rho_b = rho_b
        self.generated = generated
        self.sink = sink
        self.n_frames = 0
        shape = ter.z.shape
        self.max_depth = np.zeros(shape)
        self.max_speed = np.zeros(shape)
        self.max_pb = np.full(shape, -np.inf)
        self.max_p_rel = np.full(shape, -np.inf)
        self.n_reached = 0  # cells with max_depth > threshold, kept by ``_fold_peaks``
        self.pairs = None  # the physics' kept pairs (``share_pairs``), for the gridding lengths
        self.last: dict = {}
        self.rows: list[dict] = []
        self.last_snap: dict | None = None
        self._stepped_t: float | None = None  # the time of the last ``step``
        self.erosion = None
        if sink is not None:
            sink.start(ter, dim)

    # ------------------------------------------------------------------ gridding
    def grid(self, snap: dict) -> dict:
        """The grids of one snapshot (``engine.gridding``), and its peaks folded in. At an output
        time the solver has just called ``step`` on the same state: its sums are used as they are.
        The arrays are the gridder's own (``Gridder.fields``): the next call overwrites them, so a
        caller that keeps a frame copies it (``CollectingSink`` does)."""
        self.join()
        if snap["t"] == self._stepped_t:
            return self.gridder.fields()
        act = snap["active"] & (snap["H"] > 0)
        phase = snap.get("phase")
        pore = np.ones(act.shape[0], np.bool_) if phase is None else (phase == 0)
        self.gridder.accumulate(snap["x"], snap["vol"], snap["hsm"], snap["speed"], snap["pb"], snap["p_rel"],
                                act, pore)
        self._fold_peaks()
        return self.gridder.fields()

    def _fold_peaks(self):
        self.n_reached += self.gridder.peaks(self.threshold, self.max_depth, self.max_speed, self.max_pb,
                                             self.max_p_rel)

    def join(self) -> None:
        """Wait for the step being gridded beside the time loop (re-raising what it raised)."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    def _grid_step(self, x, vol, hsm, speed, pb, p_rel, act, pore, b, gact, pressures) -> None:
        self.gridder.accumulate(x, vol, hsm, speed, pb, p_rel, act, pore, b=b, gact=gact, pressures=pressures)
        self._fold_peaks()

    def share_pairs(self, pairs) -> None:
        """``pairs()``: the pairs the time loop's last depth pass kept (``rhs.Mixture.support_pairs``),
        which ``step`` is called right after, at the same state and in its node order, so the
        gridding lengths read them where they are exact (``Gridder.lengths``)."""
        self.pairs = pairs

    def _buffers(self, n: int) -> dict:
        """Two sets of the per-step arrays, used in turn: with ``overlap`` the second thread still
        reads one set while the next step fills the other (``step`` joins it before the set is
        used again)."""
        if self._bufs is None or self._bufs[0]["act"].shape[0] != n:
            self._bufs = [{"act": np.zeros(n, np.bool_), "gact": np.zeros(n, np.bool_), "p_rel": np.zeros(n)}
                          for _ in range(2)]
            self._ones = np.ones(n, np.bool_)
        self._turn ^= 1
        return self._bufs[self._turn]

    def step(self, P, rhs0, t: float) -> None:
        """Every time step: fold the nodes' state into the peak rasters (not only at output times).
        The per-node fields are made in one pass (``step_fields``) into arrays made once, and
        what the gridder would decide of them (which nodes, whether any carries a pressure) is
        decided here, so that the second thread runs only the kernels."""
        buf = self._buffers(P.n)
        act, gact, p_rel = buf["act"], buf["gact"], buf["p_rel"]
        any_g, any_pb, any_pr = step_fields(P.active, P.H, P.vol, rhs0.hn, rhs0.gl, rhs0.H_mix, rhs0.cos, P.pb,
                                            float(self.rho_b), act, gact, p_rel)
        if P.phase is None:
            pore, pore_all = self._ones, True
        else:
            pore = P.phase == 0
            pore_all = bool(pore.all())
        pressures = not (pore_all and not any_pb and not any_pr)  # as ``Gridder.accumulate`` decides
        # the gridding lengths here (they read the depth pass's pairs, which the next evaluation
        # overwrites); the scatter and the fold, on copies, beside the next step's physics
        if self.overlap is None:
            import numba

            self.overlap = P.n >= OVERLAP_MIN_NODES and cores() > numba.get_num_threads()
        if any_g:
            b = self.gridder.lengths(P.x, P.hsm, gact, pore, None if self.pairs is None else self.pairs())
            if self.overlap:
                b = b.copy()  # the next step's lengths are made in the same array while this one scatters
        else:
            b = np.zeros(P.n)
        self.join()
        self._shown = self.n_reached
        if self.overlap:  # the second thread works on copies: the time loop overwrites these arrays
            self._pending = _pool().submit(self._grid_step, P.x.copy(), P.vol.copy(), P.hsm, rhs0.speed.copy(),
                                           P.pb.copy(), p_rel, act, pore, b, gact, pressures)
        else:
            self._grid_step(P.x, P.vol, P.hsm, rhs0.speed, P.pb, p_rel, act, pore, b, gact, pressures)
        self._stepped_t = t

    # ------------------------------------------------------------------ per output time
    def footprint_cells(self) -> int:
        """Cells whose peak depth has exceeded the front threshold so far (the stop rule
        ``energy_and_front`` watches it grow): a count kept as the peaks are folded, so reading it
        costs nothing on the raster's scale; through the step before the last ``step`` (that
        step may still be gridding beside the time loop), with or without ``overlap``."""
        return self._shown

    def front_frame(self) -> tuple[float, float, int]:
        """(x0, y0, mode) of the front's reach that the stop rule watches (``solver.front_reach``),
        measured as the runout is: from the runout's origin, along x in 1D (mode 1), the
        straight-line distance past the origin on a generated terrain (mode 2), else the
        straight-line distance (mode 0)."""
        mode = 1 if self.dim == 1 else 2 if self.generated else 0
        return float(self.origin[0]), float(self.origin[1]) if self.origin.size > 1 else 0.0, mode

    def front_distance(self, x: np.ndarray) -> np.ndarray:
        if self.generated or self.dim == 1:
            return x[:, 0] - self.origin[0]
        return np.hypot(x[:, 0] - self.origin[0], x[:, 1] - self.origin[1])

    def __call__(self, snap: dict) -> None:
        act = snap["active"]
        hn = snap["hn"]
        snap["p_rel"] = np.where(hn > 1e-9, snap["pb_over_gh"] / self.rho_b, 0.0) if self.rho_b > 0 \
            else np.zeros_like(hn)
        phase = snap.get("phase")
        g = self.grid(snap)
        solid = g.pop("pore_depth")
        if phase is not None:
            fluid = np.maximum(g["depth"] - solid, 0.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                por = np.where(g["depth"] > 1e-4, fluid / np.maximum(g["depth"], 1e-300), np.nan)
            g.update({"solid_depth": solid, "fluid_depth": fluid, "porosity": por})
        self.last = g
        self.last_snap = snap
        fx, fd = self.reach(g["depth"])
        t = snap["t"]
        extra = {}
        if phase is not None:
            for name, key, m in (("solid", "solid_depth", phase == 0), ("fluid", "fluid_depth", phase == 1)):
                pfx, pfd = self.reach(g[key])
                extra[f"{name}_front_x"] = pfx
                extra[f"{name}_front_distance"] = pfd
                extra[f"{name}_volume_m3"] = float(snap["vol"][act & m].sum())
        if self.rows and math.isfinite(fd) and math.isfinite(self.rows[-1]["front_distance"]) \
                and t > self.rows[-1]["t"]:
            fs = (fd - self.rows[-1]["front_distance"]) / (t - self.rows[-1]["t"])
        else:
            fs = 0.0
        vol = snap["vol"]
        sp = snap["speed"]
        total = float(vol[act].sum())
        moving = act & (sp > 0.01)
        self.rows.append({
            "t": t,
            "front_x": fx,
            "front_distance": fd,
            "front_speed": fs,
            "mean_speed": float((vol[act] * sp[act]).sum() / total) if total > 0 else 0.0,
            "max_speed": float(sp[act].max()) if act.any() else 0.0,
            "volume_m3": total,
            "volume_moving_m3": float(vol[moving].sum()),
            "max_basal_excess_pa": float(snap["pb"][act].max()) if act.any() else 0.0,
            "mean_p_rel": self._mean_p_rel(snap, act, phase),
            "kinetic_energy_j": snap["ke"],
            "volume_eroded_m3": self.erosion.volume_eroded if self.erosion is not None else 0.0,
            **extra,
        })
        if self.sink is not None:
            prof = None
            if self.dim == 1:
                prof = {"x": snap["x"][:, 0].copy(), "hn": hn.copy(), "speed": sp.copy(), "pb": snap["pb"].copy(),
                        "p_column": snap.get("p_column"), "phase": None if phase is None else phase.copy()}
            self.sink.frame(t, g, prof, tiles=self.gridder.tiles)
        self.n_frames += 1

    @staticmethod
    def _mean_p_rel(snap, act, phase) -> float:
        """Volume-weighted mean p_rel of the nodes that carry pore pressure (two phases: the
        solid nodes; the fluid nodes carry none and would dilute it by the porosity)."""
        m = act if phase is None else act & (phase == 0)
        total = float(snap["vol"][m].sum())
        return float((snap["vol"][m] * snap["p_rel"][m]).sum() / total) if total > 0 else 0.0

    # ------------------------------------------------------------------ end of run
    def reach(self, depth: np.ndarray) -> tuple[float, float]:
        """(largest x, largest distance from the origin) of the cells with depth >= threshold.

        In 1D the crossing of the threshold is located between cells by linear interpolation.
        """
        ter = self.ter
        xs, ys = ter.cell_centres()
        wet = depth >= self.threshold
        if not wet.any():
            return float("nan"), float("nan")
        if self.dim == 1:
            d = depth[0]
            k = int(np.nonzero(d >= self.threshold)[0].max())
            x = xs[k]
            if k + 1 < d.size and d[k] > d[k + 1]:
                x += ter.dx * (d[k] - self.threshold) / (d[k] - d[k + 1])
            return float(x), float(x - self.origin[0])
        iy, ix = np.nonzero(wet)
        X = xs[ix]
        Y = ys[iy]
        if self.generated:
            dist = X - self.origin[0]
        else:
            dist = np.hypot(X - self.origin[0], Y - self.origin[1])
        return float(X.max()), float(dist.max())

    def runout(self, key: str = "depth") -> tuple[float, float]:
        """Runout (straight-line distance from the origin to the farthest deposited cell), front x."""
        dep = self.last[key]
        if self.dim == 1:
            fx, fd = self.reach(dep)
            return (max(fd, 0.0) if math.isfinite(fd) else 0.0), fx
        wet = dep >= self.threshold
        if not wet.any():
            return 0.0, float("nan")
        xs, ys = self.ter.cell_centres()
        iy, ix = np.nonzero(wet)
        X = xs[ix]
        Y = ys[iy]
        d = np.hypot(X - self.origin[0], Y - self.origin[1])
        if self.generated:
            d = np.where(X >= self.origin[0], d, 0.0)
        return float(d.max()), float(X.max())
