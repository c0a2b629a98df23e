"""The time loop (thesis 4.8): one step as a pipeline of named pieces.

Each step: stage 1 of the right-hand side at the current state (``engine/rhs.py``), the pore
models' height source at that state's overburden (``substeps.OverburdenLoad.load``), observe
(outputs, stop criterion: ``Observer``), the time step (``engine/integrators.py``), the
Runge-Kutta stages (``Stepper``), then the sub-steps the scene needs (``engine/substeps.py``:
walls, drag, pore pressure, smoothing, leaving the terrain, entrainment), chosen once before
the loop. The loop does no I/O: ``simulate`` calls ``on_output(snapshot)`` at output times
and ``progress(t, info)`` every ~0.5 s of wall time: once before the first step with
``stage = "compiling"`` (the kernels compile, or load from Numba's cache, in the first step),
then ``stage = "running"`` with the steps per second since the first step and the expected end
(``engine.progress.Eta``: wall seconds left, the end time and whether the flow is expected to
come to rest first), and once after the last step with ``stage = "done"`` and the stop reason.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit

from engine.errors import NumericalInstability
from engine.integrators import TIME_STEP_RULES, Stepper, time_step
from engine.progress import Eta
from engine.rhs import model_for
from engine.substeps import Increment, LeaveDomain, OverburdenLoad, phase_volumes, pipeline


class Cancelled(Exception):
    """Raised by a progress callback to stop a run cleanly."""


@dataclass
class Physics:
    g: float
    rho: float  # density of the flowing column
    rho_b: float  # density carried by the grain contacts (rho - rho_w if saturated)
    rho_w: float
    law_id: int
    law_params: np.ndarray
    curvature: bool = True
    pore_model: str = "none"  # none | cosine | fd
    c_v: float = 0.0
    E_m: float = 0.0
    nz: int = 20
    fd_scheme: int = 2
    fd_theta: float = 0.5
    fd_porosity: bool = True  # two phases: the porosity term of eq. 4.53 in the FD columns
    fd_init: int = 0  # initial profile of the FD columns: 0 linear, 1 cosine, 2 uniform
    unload_to_zero: bool = True  # an undrained unloading takes the excess down to zero, not below (pore_pressure.unloading)
    drained: np.ndarray | None = None  # permeable-zone raster (ny, nx) of 0/1 on the terrain grid
    # two-phase (phase 0 = solid, 1 = fluid); for one phase only row 0 is used
    law_ids: np.ndarray | None = None  # (2,) basal law id per phase
    params2: np.ndarray | None = None  # (2, K) basal law params per phase
    rho_f: np.ndarray | None = None  # (2,) density dividing the friction force, per phase
    rho_s: float = 2650.0
    por0: float = 0.4  # release porosity (pore volume of the skeleton)
    drag_law: int = -1
    drag_params: np.ndarray | None = None

    def laws(self):
        if self.law_ids is None:
            self.law_ids = np.array([self.law_id, self.law_id], np.int64)
            p = self.law_params
            self.params2 = np.ascontiguousarray(np.stack([p, p]))
            self.rho_f = np.array([self.rho, self.rho])
        return self.law_ids, self.params2, self.rho_f


@dataclass
class Numerics:
    dim: int
    kernel_id: int = 0
    integrator: str = "heun"
    cfl: float = 0.25
    alpha: float = 0.3
    velocity_mixing: float = 0.0  # c_lat of the lateral momentum exchange (0: off)
    shepard: bool = True
    smoothing: str = "constant"
    hsm_max_factor: float = 50.0
    stop_ke_fraction: float = 0.01
    max_steps: int = 2_000_000
    kernel_scale: float = 1.0  # 1 / (lattice sum of the kernel at the initial spacing)
    time_step: str = "thesis"  # thesis (eq. 4.76) | lagrangian
    stop_rule: str = "energy_and_front"  # energy_and_front | energy_and_moving | energy | energy_and_reach | energy_and_front
    stop_length: float = 1.0  # energy_and_reach / energy_and_front: one DTM cell (m): the reach below which a creeping tail is at rest, the tail's travel that sets the front rule's window
    neighbour_skin: float = 0.2  # Verlet skin as a fraction of the kernel support
    threads: int | None = None  # Numba threads (None: threads_for)


@dataclass
class Particles:
    x: np.ndarray  # (N, 2)
    v: np.ndarray  # (N, 2)
    vol: np.ndarray  # (N,) volume (m3; 1D: m2 per unit width)
    H: np.ndarray  # (N,) vertical depth (m)
    hsm: np.ndarray  # (N,) smoothing length (m)
    pb: np.ndarray  # (N,) basal excess pore pressure (Pa)
    active: np.ndarray  # (N,) bool: False once a node leaves the terrain
    p: np.ndarray | None = None  # (N, nz) FD pore-pressure columns
    pbar: np.ndarray | None = None  # (N,) depth-averaged excess pore pressure (Pa), two phases
    phase: np.ndarray | None = None  # (N,) int8: 0 solid / mixture, 1 fluid (two-phase runs)
    order: np.ndarray | None = None  # (N,) the original index of each node, once sorted

    FIELDS = ("x", "v", "vol", "H", "hsm", "pb", "active", "p", "pbar", "phase", "order")

    @property
    def n(self):
        return self.x.shape[0]

    def reorder(self, perm: np.ndarray) -> None:
        """Put node perm[k] at position k in every per-node array."""
        if self.order is None:
            self.order = np.arange(self.n)
        for name in self.FIELDS:
            a = getattr(self, name)
            if a is not None:
                setattr(self, name, np.ascontiguousarray(a[perm]))

    def restore_order(self) -> None:
        """Back to the nodes' original order (as built from the release)."""
        if self.order is not None:
            self.reorder(np.argsort(self.order, kind="stable"))
            self.order = None

    def phase_or_zeros(self) -> np.ndarray:
        """The phase of every node (all 0, the mixture, in one-phase runs)."""
        return self.phase if self.phase is not None else np.zeros(self.n, np.int8)


# Why a run ended (``RunResult.stop_reason``, reported in summary.json).
STOP_REASONS = {
    "stopped": "the flow came to rest (stop criterion met)",
    "at_rest": "nothing moved: the released mass is held at rest",
    "end_time": "end_time reached before the flow came to rest",
    "all_left": "every node left the DTM",
    "max_steps": "numerics.max_steps reached",
}


@dataclass
class RunResult:
    particles: Particles
    t: float
    n_steps: int
    n_rhs: int
    stopped_at_s: float | None
    wall_s: float
    volume_left_domain: float
    peak_ke: float
    history: list = field(default_factory=list)
    stop_reason: str = "end_time"
    n_neighbour_builds: int = 0
    threads: int = 1
    volume_initial: float = 0.0  # every node at t = 0: the release, both phases, free water
    volume_initial_phase: tuple = (0.0, 0.0)  # (solid or mixture, fluid)
    volume_left_phase: tuple = (0.0, 0.0)
    losses: list = field(default_factory=list)  # what left the DTM, per edge


# Below this many nodes a run uses one thread: a parallel region costs a few microseconds on
# an idle machine and a scheduler time slice on a busy one (a worker shares its cores), more
# than the region saves.
PARALLEL_MIN_NODES = 20_000


def threads_for(requested: int | None, n: int) -> int:
    """The Numba threads a run of n nodes uses."""
    top = numba.config.NUMBA_NUM_THREADS
    if requested:
        return max(1, min(requested, top))
    return 1 if n < PARALLEL_MIN_NODES else top


# energy_and_front (docs/accuracy-vs-cost.md, "the projection"): from FRONT_WATCH x
# stop_ke_fraction of the peak energy on, the front's reach R and the footprint's cell count are
# kept at every step; the rates over the trailing FRONT_WINDOW x t, projected over the time left
# to end_time, must change R by at most FRONT_REACH_TOL x R and the count by at most
# FRONT_AREA_TOL x the count (half the 1 % / 2 % the stop rule keeps)
FRONT_WATCH = 10.0
FRONT_WINDOW = 1.0 / 8.0
FRONT_REACH_TOL = 0.005
FRONT_AREA_TOL = 0.01


@njit(cache=True, nogil=True)
def front_reach(x, H, active, cx, cy, threshold, mode=0):
    """The front's reach: the largest distance from (cx, cy) of the active nodes deeper than
    ``threshold`` (0 where none is), continuous in the nodes' positions (not a cell count).
    ``mode`` as the runout is measured (``Recorder.front_frame``): 0 the straight-line distance,
    1 along x (1D), 2 the straight-line distance of the nodes at or past cx (a generated
    terrain's runout, from the release's downslope edge)."""
    r = 0.0
    for i in range(x.shape[0]):
        if active[i] and H[i] > threshold:
            dx = x[i, 0] - cx
            if mode == 1:
                d = dx
            elif mode == 2 and dx < 0.0:
                continue
            else:
                dy = x[i, 1] - cy
                d = math.sqrt(dx * dx + dy * dy)
            if d > r:
                r = d
    return r


def front_projection(hist, t: float, end: float, window: float = FRONT_WINDOW, t_grew: float | None = None):
    """(reach change, count change) that the rates over the trailing ``window`` x t project over
    the time left, ``end - t``, from ``hist``, a sequence of (t, reach, count) with the newest
    last; None while the history does not span the window. The reach's rate is
    max(0, R(t) - R(t - T_w)) / T_w, the count's (n(t) - n(t - T_w)) / T_w, each against the
    newest sample at or before t - T_w; and, the count being whole cells (its difference reads
    0 between two growths further apart than T_w), at least one cell per the time since it last
    grew, ``t_grew``."""
    tw = window * t
    if not hist or tw <= 0.0 or hist[0][0] > t - tw:
        return None
    ref = hist[0]
    for h in hist:
        if h[0] > t - tw:
            break
        ref = h
    span = t - ref[0]
    left = max(0.0, end - t)
    now = hist[-1]
    rate_n = max(0, now[2] - ref[2]) / span
    if t_grew is not None and t > t_grew:
        rate_n = max(rate_n, 1.0 / (t - t_grew))
    return max(0.0, now[1] - ref[1]) / span * left, rate_n * left


def creep_reach(v_tail: float, ke: float, ke_before: float, dt: float, remaining: float) -> float:
    """How far the flow's fastest 1 % of volume (speed ``v_tail``) can still move: its speed decays
    as the square root of the kinetic energy, which fell from ``ke_before`` to ``ke`` over the last
    ``dt``; at that rate, KE ~ exp(-t / tau) with tau = dt / ln(ke_before / ke), the speed takes
    2 tau to fall by e and the distance left within the ``remaining`` time is
    v 2 tau (1 - exp(-remaining / (2 tau))). Not decaying: v x remaining (docs/accuracy-vs-cost.md)."""
    if remaining <= 0.0 or v_tail <= 0.0:
        return 0.0
    if not (ke_before > ke > 0.0 and dt > 0.0):
        return v_tail * remaining
    tau2 = 2.0 * dt / math.log(ke_before / ke)
    return v_tail * tau2 * -math.expm1(-remaining / tau2)


def tail_speed(speed: np.ndarray, vol: np.ndarray, active: np.ndarray, frac: float = 0.01) -> float:
    """The speed exceeded by ``frac`` of the active volume."""
    sp, vo = speed[active], vol[active]
    if sp.size == 0:
        return 0.0
    o = np.argsort(-sp)
    c = np.cumsum(vo[o])
    return float(sp[o[min(int(np.searchsorted(c, frac * c[-1])), sp.size - 1)]])


@njit(cache=True, nogil=True)
def _observe(vol, speed, a, H, active):
    """(kinetic energy / rho, active volume, volume faster than 0.1 m/s, all finite)."""
    ke = 0.0
    total = 0.0
    mov = 0.0
    ok = True
    for i in range(vol.shape[0]):
        if not active[i]:
            continue
        s = speed[i]
        ke += vol[i] * s * s
        total += vol[i]
        if s > 0.1:
            mov += vol[i]
        if not (math.isfinite(a[i, 0]) and math.isfinite(a[i, 1]) and math.isfinite(H[i])):
            ok = False
    return 0.5 * ke, total, mov, ok


class Observer:
    """Outputs at output times and the stop criterion, once per step at stage 1; an
    ``on_output`` with a ``step(P, rhs, t)`` method is also called every step."""

    def __init__(self, phys, num, end_time, output_interval, on_output):
        self.num, self.phys = num, phys
        self.end, self.dt_out, self.on_output = end_time, output_interval, on_output
        self.on_step = getattr(on_output, "step", None)  # e.g. the recorder's peak rasters
        self.next_out = 0.0
        self.peak_ke = 0.0
        self.history: list = []
        self.last_t = None
        self.ke = 0.0
        # energy_and_front: the footprint's cell count (``on_output.footprint_cells()``, a running
        # count kept by the peak rasters' fold) and the front's reach (``front_reach``: of the nodes
        # deeper than ``on_output.threshold``, from the runout's origin as ``on_output.front_frame()``
        # gives it, else from the release's centroid), kept at every step once the energy is under
        # FRONT_WATCH x its threshold (``front``: (t, reach, count) over the trailing window)
        self.footprint = getattr(on_output, "footprint_cells", None)
        self.threshold = getattr(on_output, "threshold", None)
        frame = getattr(on_output, "front_frame", None)
        self.frame = frame() if frame is not None else None  # (x0, y0, mode)
        self.n_foot, self.t_grew = -1, 0.0  # the count and when it last grew (read every step)
        self.watching = False
        self.front: deque = deque()

    def _emit(self, P, rhs, t, ke):
        self.history.append({"t": t, "ke": ke})
        self.last_t = t
        if self.on_output is not None:
            self.on_output(_snapshot(P, rhs, t, ke))

    def _watch_front(self, P, rhs, t: float) -> None:
        """One (t, reach, count) more, the samples older than the window's start dropped (the
        newest at or before t - FRONT_WINDOW t kept)."""
        r = 0.0
        if self.threshold is not None and self.frame is not None:
            x0, y0, mode = self.frame
            r = front_reach(P.x, rhs.H, P.active, x0, y0, float(self.threshold), mode)
        f = self.front
        f.append((t, r, self.n_foot))
        start = t - FRONT_WINDOW * t
        while len(f) > 1 and f[1][0] <= start:
            f.popleft()

    def _front_still(self, P, rhs, t: float) -> bool:
        """energy_and_front, checked at every step once the energy is under its threshold: what
        the time left to end_time can still change at the current rates is within half the
        tolerances, or neither the fastest 1 % of the volume nor the front (at its rate) can move
        a cell (``stop_length``) before end_time (a front of fewer nodes than 1 % of the volume
        can outrun that tail: the Trondheim rack's). The rates are taken over the trailing T_w = FRONT_WINDOW x t from the front's
        history (``front_projection``): the reach R of the nodes deeper than the front threshold
        (continuous in the nodes' positions, so a front slower than a cell per window still
        shows its pace) and the footprint's cell count n (at least one cell per the time since it
        last grew: whole cells further apart than T_w read no rate); the run stops once
        rate_R (end - t) <= FRONT_REACH_TOL R and rate_n (end - t) <= FRONT_AREA_TOL n, the
        history spanning T_w (before it does, neither clause stops the run). A trickle adding a cell now and then, or a tail moving inside the
        footprint, projects to less than that and does not hold the run open; a front still
        advancing does (docs/accuracy-vs-cost.md). Without a footprint to watch, the energy
        alone; without a front threshold (``on_output.threshold``), the footprint alone."""
        if self.footprint is None:
            return True
        v = tail_speed(rhs.speed, P.vol, P.active)
        p = front_projection(self.front, t, self.end, t_grew=self.t_grew)
        if p is None:  # the history does not span the window yet: no rate to go by
            return False
        if max(v * (self.end - t), p[0]) < self.num.stop_length:
            return True
        now = self.front[-1]
        return p[0] <= FRONT_REACH_TOL * now[1] and p[1] <= FRONT_AREA_TOL * now[2]

    def _crept(self, P, rhs, t, ke) -> bool:
        """energy_and_reach: the tail still moving cannot move a cell (``stop_length``) any more."""
        past = [h for h in self.history[-2:] if h["t"] < t]
        if not past:
            return False
        v = tail_speed(rhs.speed, P.vol, P.active)
        return creep_reach(v, ke, past[-1]["ke"], t - past[-1]["t"], self.end - t) < self.num.stop_length

    def __call__(self, P, rhs, t, n_steps) -> str | None:
        """Emit what is due; return why the run ends now, or None."""
        num = self.num
        ke, total, moving, ok = _observe(P.vol, rhs.speed, rhs.a, rhs.H, P.active)
        if not ok:
            hint = ""
            if P.phase is not None and self.phys.pore_model == "fd" and self.phys.fd_porosity:
                hint = ("; two phases with SPH-FD: where the drag locks the phases the porosity term of "
                        "eq. 4.53 amplifies the noise of the porosity rate, try "
                        "pore_pressure.porosity_source = false")
            raise NumericalInstability(f"non-finite state at t = {t:.4g} s (step {n_steps}){hint}")
        ke *= self.phys.rho
        self.ke = ke
        self.peak_ke = max(self.peak_ke, ke)
        if self.on_step is not None:
            self.on_step(P, rhs, t)
        scale = max(1.0, self.end)
        due = t >= self.next_out - 1e-9 * scale
        if due:
            self._emit(P, rhs, t, ke)
            self.next_out += self.dt_out
        if num.stop_rule == "energy_and_front" and self.footprint is not None:
            if self.frame is None:  # no runout origin: the release's (the first step's) volume centroid
                w = np.where(P.active, P.vol, 0.0)
                c = (P.x * w[:, None]).sum(axis=0) / max(w.sum(), 1e-300)
                self.frame = (float(c[0]), float(c[1]), 0)
            n = int(self.footprint())  # a running count, free to read
            if n > self.n_foot:
                self.n_foot, self.t_grew = n, t
            # the front's history from FRONT_WATCH x the energy threshold on (an O(N) pass a step)
            self.watching = self.watching or (num.stop_ke_fraction > 0 and self.peak_ke > 0
                                              and ke < FRONT_WATCH * num.stop_ke_fraction * self.peak_ke)
            if self.watching:
                self._watch_front(P, rhs, t)
        reason = None
        if t >= self.end - 1e-12 * scale:
            reason = "end_time"
        elif total == 0.0 and not P.active.any():
            reason = "all_left"
        elif num.stop_ke_fraction > 0 and self.peak_ke > 0 and ke < num.stop_ke_fraction * self.peak_ke \
                and t > 2 * self.dt_out and (num.stop_rule == "energy"
                                             or (num.stop_rule == "energy_and_front" and self._front_still(P, rhs, t))
                                             or (num.stop_rule in ("energy_and_moving", "energy_and_reach")
                                                 and moving < 0.01 * total)
                                             or (num.stop_rule == "energy_and_reach" and self._crept(P, rhs, t, ke))):
            reason = "stopped"
        elif num.stop_ke_fraction > 0 and self.peak_ke == 0.0 and t > min(self.end, 1.0):
            reason = "at_rest"
        elif n_steps >= num.max_steps:
            reason = "max_steps"
        if reason is not None and self.last_t != t:
            self._emit(P, rhs, t, ke)
        return reason


def simulate(P: Particles, terrain, walls: np.ndarray, phys: Physics, num: Numerics,
             end_time: float, output_interval: float, on_output=None, progress=None,
             erosion=None) -> RunResult:
    """Integrate from t = 0 to ``end_time`` (or until the flow has stopped)."""
    before = numba.get_num_threads()
    threads = threads_for(num.threads, P.n)
    numba.set_num_threads(threads)
    try:
        res = _simulate(P, terrain, walls, phys, num, end_time, output_interval, on_output, progress, erosion)
    finally:
        numba.set_num_threads(before)
    res.threads = threads
    return res


def _simulate(P, terrain, walls, phys, num, end_time, output_interval, on_output, progress, erosion):
    v_init = phase_volumes(P, np.ones(P.n, np.bool_))
    walls = np.ascontiguousarray(walls, dtype=np.float64).reshape(-1, 4)
    terrain = erosion.terrain if erosion is not None else terrain
    model = model_for(P, terrain, walls, phys, num)
    stepper = Stepper(num.integrator, model, P)
    model.prepare(P, stepper.ns)
    steps = pipeline(model, P, phys, num, terrain, walls, erosion)
    loads = [s for s in steps if isinstance(s, OverburdenLoad)]  # the pore models' height source
    observe = Observer(phys, num, end_time, output_interval, on_output)
    if hasattr(on_output, "share_pairs"):  # the recorder's gridding lengths read the depth pass's pairs
        on_output.share_pairs(model.support_pairs)
    rule = TIME_STEP_RULES[num.time_step]
    rhs0 = model.stages[0]
    sort = P.n >= SORT_MIN_NODES
    t, n_steps, n_rhs = 0.0, 0, 0
    wall0 = last_prog = time.perf_counter()
    wall1 = None  # the end of the first step: the kernels are compiled by then
    eta = Eta(end_time, num.stop_ke_fraction)
    if progress is not None:
        progress(0.0, {"stage": "compiling", "steps": 0, "particles": int(P.active.sum()), "steps_per_s": 0.0})
    while True:
        if sort and not model.nl.valid(P.x, P.hsm, P.active):
            _sort_by_cell(P, model, steps)
        model.evaluate(P, P.x, P.v, rhs0)
        model.accept(P, rhs0)
        for pl in loads:  # the excess of the accepted state's load, before outputs and later stages
            pl.load(P, rhs0)
        n_rhs += 1
        reason = observe(P, rhs0, t, n_steps)
        if reason is not None:
            break
        dt = num.cfl * time_step(P.hsm, rhs0.gp, rhs0.H_mix, rhs0.speed, rhs0.vrel, rhs0.a, P.active, rule)
        dt = min(dt, observe.next_out - t, end_time - t, output_interval)
        if not dt > 0:
            dt = max(observe.next_out - t, 1e-9)
        xn, vn, dH = stepper.step(P, dt)
        n_rhs += stepper.ns - 1
        x0 = P.x  # the arrays swap: the stepper writes the next step over the old state
        P.x, stepper.xn = xn, P.x
        P.v, stepper.vn = vn, P.v
        inc = Increment(x0=x0, dH=dH, v0=stepper.vn)  # stepper.vn: the velocities at the step's start
        for sub in steps:
            sub(P, rhs0, inc, dt)
        t += dt
        n_steps += 1
        now = time.perf_counter()
        if wall1 is None:
            wall1 = now
        if progress is not None and now - last_prog > 0.5:
            last_prog = now
            eta.add(now, t, observe.ke, observe.peak_ke)
            left, t_end, why = eta.eta()
            timed = n_steps > 1 and now > wall1
            progress(t, {"stage": "running" if timed else "compiling", "steps": n_steps,
                         "particles": int(P.active.sum()),
                         "steps_per_s": (n_steps - 1) / (now - wall1) if timed else 0.0,
                         "eta_s": left, "end_estimate_s": t_end, "ends_by": why,
                         "ke_fraction": observe.ke / observe.peak_ke if observe.peak_ke > 0 else None})
    if progress is not None:
        progress(t, {"stage": "done", "stop_reason": reason, "steps": n_steps, "particles": int(P.active.sum()),
                     "steps_per_s": (n_steps - 1) / (time.perf_counter() - wall1)
                     if wall1 is not None and n_steps > 1 else 0.0})
    P.restore_order()
    out = next(s for s in steps if isinstance(s, LeaveDomain))
    return RunResult(P, t, n_steps, n_rhs, t if reason in ("stopped", "at_rest") else None,
                     time.perf_counter() - wall0, out.volume_out, observe.peak_ke, observe.history,
                     stop_reason=reason, n_neighbour_builds=model.nl.n_builds,
                     volume_initial=sum(v_init), volume_initial_phase=v_init,
                     volume_left_phase=tuple(out.volume_out_phase), losses=out.losses())



# Runs of at least this many nodes are sorted by neighbour-list cell whenever the list is
# rebuilt at the start of a step, so that neighbours sit close in memory (smaller runs fit
# in the caches; benchmarks/bench_rhs.py measures the gain on a shuffled lattice).
SORT_MIN_NODES = 20_000


def _sort_by_cell(P: Particles, model, steps) -> None:
    """Reorder the nodes (and every per-node array of the model and the sub-steps) by the
    cell of a grid of the neighbour list's cell size, row by row."""
    nl = model.nl
    act = P.active
    hsm_mean = float(P.hsm[act].mean()) if act.any() else 1.0
    size = nl.sup * hsm_mean * (1.0 + nl.skin_factor)
    x = P.x
    ix = np.floor((x[:, 0] - x[:, 0].min()) / size).astype(np.int64)
    iy = np.floor((x[:, 1] - x[:, 1].min()) / size).astype(np.int64)
    key = np.where(act, iy * (ix.max() + 1) + ix, np.iinfo(np.int64).max)
    perm = np.argsort(key, kind="stable")
    P.reorder(perm)
    model.reorder(perm)
    for sub in steps:
        if hasattr(sub, "reorder"):
            sub.reorder(perm)


def _snapshot(P: Particles, rhs0, t: float, ke: float) -> dict:
    if P.order is not None:  # outputs keep the nodes' original order
        back = np.argsort(P.order, kind="stable")
        return _snapshot_at(P, rhs0, t, ke, back)
    return _snapshot_at(P, rhs0, t, ke, slice(None))


def _snapshot_at(P: Particles, rhs0, t: float, ke: float, k) -> dict:
    act = P.active[k]
    hn = np.where(act, rhs0.hn[k], 0.0)
    gl = rhs0.gl[k]
    # p_rel = dp_b / (rho' g cos(theta) h) (eq. 5.3; the overburden of substeps.overburden) over
    # the mixture's normal depth (two phases: h_s + h_w at the solid node, the column its FD grid
    # spans; one phase: the node's own depth); 0 where there is no depth
    hn_mix = np.where(act, rhs0.H_mix[k] * rhs0.cos[k], 0.0)
    load = gl * hn_mix
    pb_over_gh = np.where(load > 0, P.pb[k] / np.where(load > 0, load, 1.0), 0.0)
    return {
        "t": t,
        "x": P.x[k].copy(),
        "v": P.v[k].copy(),
        "speed": np.where(act, rhs0.speed[k], 0.0),
        "hn": hn,  # normal depth
        "hn_mix": hn_mix,  # normal depth of the mixture (two phases: h_s + h_w; one phase: h)
        "H": P.H[k].copy(),
        "vol": P.vol[k].copy(),
        "hsm": P.hsm[k].copy(),
        "pb": np.where(act, P.pb[k], 0.0),
        "pb_over_gh": pb_over_gh,
        "gl": gl.copy(),  # g cos(theta): the normal gravity p_rel is over
        "active": act.copy(),
        "cos": rhs0.cos[k].copy(),
        "ke": ke,
        "p_column": None if P.p is None else P.p[k].copy(),
        "phase": None if P.phase is None else P.phase[k].copy(),
    }
