"""The stop rules (engine/solver.py, ``Observer``): ``energy_and_front`` stops a run once what
the time left can still change, at the current rates, is within half the tolerances (the
front's reach R by 0.5 %, the footprint's cell count by 1 %), ``energy_and_reach`` once its
creeping tail cannot move a cell any more, where ``energy_and_moving`` holds both open while a
tail creeps.

The projection (``front_projection``): over the trailing window T_w = t / 8, rate_R =
max(0, R(t) - R(t - T_w)) / T_w and rate_n likewise; the run stops once
rate_R (end - t) <= 0.005 R and rate_n (end - t) <= 0.01 n.

The creep's reach (``creep_reach``): with the kinetic energy decaying as exp(-t / tau), the
speed decays as exp(-t / (2 tau)) and a node at speed v still moves
int_0^R v exp(-s / (2 tau)) ds = 2 tau v (1 - exp(-R / (2 tau))) within the remaining time R.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from engine.solver import (
    FRONT_WINDOW,
    Numerics,
    Observer,
    creep_reach,
    front_projection,
    tail_speed,
)


def test_reach_is_the_integral_of_the_decaying_speed():
    v0, tau, R, dt = 0.8, 7.0, 40.0, 1.0
    ke0, ke1 = 1.0, math.exp(-dt / tau)  # the energy fell at rate 1 / tau over the last dt
    s = np.linspace(0.0, R, 200_001)
    exact = float(np.trapezoid(v0 * np.exp(-s / (2 * tau)), s))
    assert creep_reach(v0, ke1, ke0, dt, R) == pytest.approx(exact, rel=1e-6)
    # not decaying: the speed holds for the remaining time; nothing left: no reach
    assert creep_reach(v0, 1.0, 1.0, dt, R) == pytest.approx(v0 * R)
    assert creep_reach(v0, ke1, ke0, dt, 0.0) == 0.0


def test_tail_speed_is_reached_by_one_percent_of_the_volume():
    speed = np.r_[np.zeros(97), 0.5, 2.0, 3.0]
    vol = np.ones(100)
    act = np.ones(100, np.bool_)
    assert tail_speed(speed, vol, act) == 3.0  # 1 % of the volume: the fastest node
    assert tail_speed(speed, vol, act, 0.02) == 2.0
    assert tail_speed(speed, vol, act, 0.025) == 0.5  # the fastest 2.5 % reaches down to 0.5 m/s
    act[99] = False
    assert tail_speed(speed, vol, act) == 2.0


def _run(rule: str, tau: float, end: float = 1000.0, cell: float = 5.0, grows_until: float | None = None,
         dt_out: float = 1.0, v_creep: float = 0.3, foot: list | None = None, grows_at: list | None = None,
         t_mid: float = 2.0, front=None, count=None, reach: list | None = None):
    """A flow of 100 equal nodes at 10 m/s until t = 2 s, then 2 % of the volume creeping at
    v(t) = exp(-(t - 2) / (2 tau)) m/s and the rest at rest: below 1 % of the peak energy from
    t = 2 s, the creeping 2 % over the 1 % of energy_and_moving (at ``v_creep`` where tau = 0).
    ``grows_until``: a footprint of one more cell every second until then. The time the rule
    stops at; ``foot`` gets the footprint then. ``grows_at``: a footprint of one more cell at
    each of these times instead; ``count(t)``: a footprint of that many cells instead. ``t_mid``:
    from 2 s to then all nodes at 2 m/s (4 % of the peak energy: under 10 x the 1 % threshold,
    over the threshold). ``front(t)``: the distance of one node (deeper than the front
    threshold, as every node) from the others, all at the origin, with front(0) = 0 (the
    release's centroid at the origin): the front's reach R; ``reach`` gets R at the stop."""
    n = 100
    num = Numerics(dim=2, stop_rule=rule, stop_length=cell)
    obs = Observer(SimpleNamespace(rho=1000.0, pore_model="none", fd_porosity=False), num, end, dt_out, None)
    obs.threshold = 0.01
    if grows_until is not None:
        obs.footprint = lambda: int(min(t, grows_until))
    if grows_at is not None:
        obs.footprint = lambda: sum(1 for g in grows_at if g <= t)
    if count is not None:
        obs.footprint = lambda: int(count(t))
    P = SimpleNamespace(vol=np.ones(n), active=np.ones(n, np.bool_), phase=None, x=np.zeros((n, 2)))
    rhs = SimpleNamespace(a=np.zeros((n, 2)), H=np.ones(n), speed=np.zeros(n))
    t, dt = 0.0, 0.25
    for k in range(40_000):
        if front is not None:
            P.x[-1, 0] = front(t)
        if t < 2.0:
            rhs.speed[:] = 10.0
        elif t < t_mid:
            rhs.speed[:] = 2.0
        else:
            rhs.speed[:] = 0.0
            rhs.speed[:2] = math.exp(-(t - 2.0) / (2 * tau)) if tau > 0 else v_creep
        if obs(P, rhs, t, k) is not None:
            if foot is not None and obs.footprint is not None:
                foot.append(obs.footprint())
            if reach is not None:
                reach.append(float(P.x[-1, 0]))
            return t if t < end else None
        t = round(t + dt, 9)
    return None


def test_a_creeping_tail_that_cannot_move_a_cell_does_not_hold_the_run_open():
    """tau = 5 s: the reach 2 tau v falls below the 5 m cell once v < 0.5 m/s, at
    t = 2 + 2 tau ln 2 = 8.93 s (the energy's rate is taken over the last output interval)."""
    t_reach = _run("energy_and_reach", 5.0)
    assert t_reach is not None and abs(t_reach - (2 + 10 * math.log(2))) <= 1.0
    # the moving rule waits until the tail is under 0.1 m/s: t = 2 + 10 ln 10 = 25.0 s
    t_moving = _run("energy_and_moving", 5.0)
    assert t_moving is not None and t_moving > t_reach + 10.0
    # the energy alone stops as soon as it is under 1 % of its peak, after two output intervals
    assert _run("energy", 5.0) <= 2.5


def test_a_tail_that_keeps_moving_holds_the_run_open():
    """A tail at a steady 0.3 m/s moves 0.3 x the remaining time: over a cell until 17 s
    before end_time, so the run goes on until then, as long as the moving rule."""
    t = _run("energy_and_reach", tau=0.0, end=100.0)
    assert t is not None and 100.0 - 5.0 / 0.3 - 1.0 <= t <= 100.0 - 5.0 / 0.3 + 1.0
    assert _run("energy_and_moving", tau=0.0, end=100.0) is None


def test_the_projection_is_the_trailing_rate_times_the_time_left():
    """(R(t) - R(t - T_w)) / T_w (end - t) and the count's likewise, against the newest sample at
    or before t - T_w (T_w = t / 8); a receding front projects no growth; no projection while the
    history does not span T_w."""
    hist = [(70.0, 100.0, 1000), (75.0, 101.0, 1010), (80.0, 103.0, 1030)]
    dr, dn = front_projection(hist, 80.0, 120.0)  # T_w = 10 s: against the sample at 70 s
    assert dr == pytest.approx(3.0 / 10.0 * 40.0) and dn == pytest.approx(30 / 10.0 * 40.0)
    assert front_projection(hist[1:], 80.0, 120.0) is None  # 75 s > 80 - 10 s: does not span
    dr, dn = front_projection([(70.0, 100.0, 1000), (80.0, 99.0, 1000)], 80.0, 120.0)
    assert dr == 0.0 and dn == 0.0
    assert FRONT_WINDOW == pytest.approx(1.0 / 8.0)


def test_the_front_rule_stops_one_window_after_the_footprint_stops_growing():
    """The tail (2 % of the volume, energy_and_moving never stops) creeps at a steady 0.3 m/s
    inside a footprint of 10,000 cells growing 10 cells a second until t = 20 s (10 x 80 s left
    projects 800 cells, over 1 %): the run stops at the first step whose trailing window, t / 8,
    starts after the last growth, t = 20 / (1 - 1/8) = 22.9 s (within one 0.25 s step; one cell
    per the time since the last growth projects under 1 % from 20.8 s), with the long run's
    footprint."""
    foot: list = []
    count = lambda t: 10_000 + 10 * math.floor(min(t, 20.0))  # noqa: E731
    t = _run("energy_and_front", tau=0.0, end=100.0, count=count, foot=foot)
    assert t is not None and 20.0 / (1 - FRONT_WINDOW) <= t <= 20.0 / (1 - FRONT_WINDOW) + 0.25
    assert foot == [10_200]
    assert _run("energy_and_moving", tau=0.0, end=100.0, count=count) is None


def test_a_small_footprint_growing_a_cell_at_a_time_holds_the_front_rule_open():
    """A footprint of 20 cells growing one cell a second until 20 s (gaps longer than the
    trailing window t / 8 until 8 s: its difference reads 0 between growths): one cell per the
    time since the last growth holds the run open until (100 - t) / (t - 20) <= 1 % of 20
    cells, t = 20 + 80 / 1.2 = 86.7 s (within one 0.25 s step; a tail at 2 m/s inside), with
    the long run's footprint; without that bound it stopped at 2.5 s, at 2 of the 20 cells."""
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=100.0, grows_until=20.0, v_creep=2.0, foot=foot)
    assert t is not None and 20.0 + 80.0 / 1.2 <= t <= 20.0 + 80.0 / 1.2 + 0.25
    assert foot == [20]


@pytest.mark.parametrize("dt_out", [1.0, 2.0])
def test_the_front_rule_stops_when_the_footprint_stops_whatever_the_output_interval(dt_out):
    """A footprint of 10,000 cells stops growing at t = 2 s while the flow goes on at 4 % of its
    peak energy until 20 s, then 2 % of the volume at 2 m/s inside it: the run stops as the
    energy gate opens (20 s, within one 0.25 s step; the history spans the window from 2 s on),
    at output intervals of 1 s and 2 s alike, with the footprint of a run to end_time."""
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=100.0, count=lambda t: 10_000 - 2 + min(t, 2.0), dt_out=dt_out,
             v_creep=2.0, foot=foot, t_mid=20.0)
    assert t is not None and 20.0 <= t <= 20.25
    assert foot == [10_000]


def test_a_creeping_tail_that_cannot_move_a_cell_before_end_time_does_not_hold_the_front_rule():
    """A tail at a steady 0.3 m/s, end_time 100 s, the footprint (artificially) growing until
    t = 90 s: the tail moves 0.3 x (100 - t) < 5 m, less than a cell, once t > 100 - 16.7 =
    83.3 s, and the run stops at the first step after that (83.5 s), growth or not."""
    t = _run("energy_and_front", tau=0.0, end=100.0, grows_until=90.0)
    assert t is not None and 100.0 - 5.0 / 0.3 < t <= 100.0 - 5.0 / 0.3 + 0.25


def _root(f, a: float, b: float) -> float:
    """The root of f in [a, b] (f(a) > 0 >= f(b)), by bisection."""
    for _ in range(200):
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) > 0 else (a, m)
    return b


def test_a_decelerating_front_holds_the_front_rule_open_until_its_projection_is_within_tolerance():
    """The front's reach R(t) = L (1 - exp(-t / tau)) (L = 1000 m, tau = 40 s) over a footprint
    of 20,000 + 20 floor(R / 5 m) cells; 2 % of the volume at 2 m/s inside it (not under a 5 m
    cell before end_time, 400 s, until 397.5 s). From ~200 s the front advances less than a cell
    in 30 s, so a rule that waits on the cell count alone stops it early; the projection holds
    it open until rate_R (end - t) <= 0.005 R. The rate over the trailing window lies between
    R'(t) and R'(t - t/8), so the stop lies between the roots of
    R'(s) (end - t) = 0.005 R(t) with s = t and s = 7 t / 8 (and within one step), and the
    runout there is within 1 % of the run to end_time's (R(400 s))."""
    L, tau, end = 1000.0, 40.0, 400.0
    R = lambda t: L * -math.expm1(-t / tau)  # noqa: E731
    dR = lambda t: L / tau * math.exp(-t / tau)  # noqa: E731
    lo = _root(lambda t: dR(t) * (end - t) - 0.005 * R(t), 10.0, end)
    hi = _root(lambda t: dR(7 * t / 8) * (end - t) - 0.005 * R(t), 10.0, end)
    reach: list = []
    t = _run("energy_and_front", tau=0.0, end=end, v_creep=2.0, front=R,
             count=lambda t: 20_000 + 20 * math.floor(R(t) / 5.0), reach=reach)
    assert t is not None and lo <= t <= hi + 0.25
    assert lo > 250.0  # not stopped where the count's gaps first exceed 30 s (~200 s)
    assert abs(reach[0] / R(end) - 1) <= 0.01


def test_a_trickle_of_cells_at_growing_gaps_does_not_hold_the_front_rule_open():
    """avaAlr's case: the flow goes on at 4 % of its peak energy until 100 s over a footprint
    of 33,600 cells whose front stands at 1,000 m, while a trickle adds two cells at a time at
    gaps of 0.8, 1.4, 3.0, 4.8, 12.4 and 27.6 s (80.8 ... 130 s); then 2 % of the volume at
    2 m/s inside it. At the gate (100 s) the trailing window (87.5-100 s) holds one growth:
    2 / 12.5 x 300 = 48 cells projected, under 1 % (336), so the run stops there, within 0.05 %
    of the long run's footprint (4 times the longest gap, 12.4 s, held the gap window to
    152 s and the next gap on)."""
    grows = [80.8, 82.2, 85.2, 90.0, 102.4, 130.0]
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=400.0, v_creep=2.0, foot=foot, t_mid=100.0,
             front=lambda t: min(t, 2.0) * 500.0, count=lambda t: 33_600 + 2 * sum(1 for g in grows if g <= t))
    assert t is not None and 100.0 <= t <= 100.25
    assert abs(foot[0] / (33_600 + 2 * len(grows)) - 1) <= 0.0005


def test_a_front_at_a_steady_pace_stops_where_the_time_left_moves_it_half_a_percent():
    """The end-time projection: the front advances at a steady 0.05 m/s from 1,000 m at 2 s
    (R(t) = 1000 + 0.05 (t - 2)), end_time 400 s: 0.05 (400 - t) <= 0.005 R(t) from
    t = 15.0005 / 0.05025 = 298.52 s (within one 0.25 s step), the runout there within 0.5 %
    of the run to end_time's; a tail at 2 m/s inside does not stop it before (397.5 s)."""
    front = lambda t: 500.0 * t if t < 2.0 else 1000.0 + 0.05 * (t - 2.0)  # noqa: E731
    reach: list = []
    t = _run("energy_and_front", tau=0.0, end=400.0, v_creep=2.0, front=front, count=lambda t: 10_000,
             reach=reach)
    t_exact = 15.0005 / 0.05025
    assert t is not None and t_exact <= t <= t_exact + 0.25
    assert abs(reach[0] / front(400.0) - 1) <= 0.005


def test_a_front_that_outruns_the_tail_holds_the_front_rule_open_while_it_can_move_a_cell():
    """The Trondheim rack's case: one node of the 100 (under 1 % of the volume) carries the
    front at a steady 0.01 m/s from 0.3 m at 2 s while the fastest 1 % of the volume creeps at
    1 mm/s (under a 2 cm cell before end_time, 10.1 s, from the gate on). The front's rate moves
    it a cell in the time left until 0.01 (10.1 - t) < 0.02, t = 8.1 s, so the run stops at the
    step after (8.25 s), not at the gate (2.5 s: the tail alone; its runout 5 % short) and not
    at the projection's 0.5 % of R (9.95 s); a front at rest from 2 s stops it at the gate."""
    front = lambda t: 0.15 * t if t < 2.0 else 0.3 + 0.01 * (t - 2.0)  # noqa: E731
    t = _run("energy_and_front", tau=0.0, end=10.1, cell=0.02, v_creep=0.001, front=front,
             count=lambda t: 6_000)
    assert t is not None and 8.1 < t <= 8.1 + 0.25
    t = _run("energy_and_front", tau=0.0, end=10.1, cell=0.02, v_creep=0.001, front=lambda t: 0.15 * min(t, 2.0),
             count=lambda t: 6_000)
    assert t is not None and 2.0 < t <= 2.5


def test_the_gaps_of_a_flow_still_over_the_energy_threshold_do_not_hold_the_front_rule():
    """The incline's case: from 2 s to 25 s the flow has 4 % of its peak energy (the front is
    watched, under 10 x the 1 % threshold, but the gate is shut), its footprint of 7,550 cells
    gaining a cell at 20, 20.5 and 21 s after a gap of 18 s; then 2 % of the volume moves on at
    2 m/s. The trailing window at the gate (21.9-25 s) holds no growth and one cell per the 4 s
    since the last projects 19 cells, under 1 %, so the run stops as the gate opens (25 s); the
    gap window's 4 x 18 s would have held it to 93 s."""
    grows = [0.0, 1.0, 2.0, 20.0, 20.5, 21.0]
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=100.0, v_creep=2.0, foot=foot, t_mid=25.0,
             count=lambda t: 7_550 + sum(1 for g in grows if g <= t))
    assert t is not None and 25.0 <= t <= 25.25
    assert foot == [7_550 + len(grows)]
