"""The stop rules (engine/solver.py, ``Observer``): ``energy_and_front`` stops a run once its
footprint has stopped growing, ``energy_and_reach`` once its creeping tail cannot move a cell
any more, where ``energy_and_moving`` holds both open while a tail creeps.

The creep's reach (``creep_reach``): with the kinetic energy decaying as exp(-t / tau), the
speed decays as exp(-t / (2 tau)) and a node at speed v still moves
int_0^R v exp(-s / (2 tau)) ds = 2 tau v (1 - exp(-R / (2 tau))) within the remaining time R.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from engine.solver import Numerics, Observer, creep_reach, tail_speed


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
         t_mid: float = 2.0):
    """A flow of 100 equal nodes at 10 m/s until t = 2 s, then 2 % of the volume creeping at
    v(t) = exp(-(t - 2) / (2 tau)) m/s and the rest at rest: below 1 % of the peak energy from
    t = 2 s, the creeping 2 % over the 1 % of energy_and_moving (at ``v_creep`` where tau = 0).
    ``grows_until``: a footprint of one more cell every second until then. The time the rule
    stops at; ``foot`` gets the footprint then. ``grows_at``: a footprint of one more cell at
    each of these times instead. ``t_mid``: from 2 s to then all nodes at 2 m/s (4 % of the
    peak energy: under 10 x the 1 % threshold, over the threshold)."""
    n = 100
    num = Numerics(dim=2, stop_rule=rule, stop_length=cell)
    obs = Observer(SimpleNamespace(rho=1000.0, pore_model="none", fd_porosity=False), num, end, dt_out, None)
    if grows_until is not None:
        obs.footprint = lambda: int(min(t, grows_until))
    if grows_at is not None:
        obs.footprint = lambda: sum(1 for g in grows_at if g <= t)
    P = SimpleNamespace(vol=np.ones(n), active=np.ones(n, np.bool_), phase=None)
    rhs = SimpleNamespace(a=np.zeros((n, 2)), H=np.ones(n), speed=np.zeros(n))
    t, dt = 0.0, 0.25
    for k in range(40_000):
        if t < 2.0:
            rhs.speed[:] = 10.0
        elif t < t_mid:
            rhs.speed[:] = 2.0
        else:
            rhs.speed[:] = 0.0
            rhs.speed[:2] = math.exp(-(t - 2.0) / (2 * tau)) if tau > 0 else v_creep
        if obs(P, rhs, t, k) is not None:
            if foot is not None and (grows_until is not None or grows_at is not None):
                foot.append(obs.footprint())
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


def test_the_front_rule_waits_for_the_footprint_to_stop_growing():
    """The tail (2 % of the volume, energy_and_moving never stops) creeps at a steady 0.3 m/s
    while the footprint grows until t = 20 s: energy_and_front stops once the footprint has not
    grown for the time that tail takes to move one 5 m cell, 5 / 0.3 = 16.7 s after the last
    growth (36.7 s, within one 0.25 s step); inside a footprint that stopped growing at t = 2 s
    (the flow's end), at 18.7 s."""
    t = _run("energy_and_front", tau=0.0, end=100.0, grows_until=20.0)
    assert t is not None and 20.0 + 5.0 / 0.3 <= t <= 20.0 + 5.0 / 0.3 + 0.25
    t = _run("energy_and_front", tau=0.0, end=100.0, grows_until=2.0)
    assert t is not None and 2.0 + 5.0 / 0.3 <= t <= 2.0 + 5.0 / 0.3 + 0.25
    assert _run("energy_and_moving", tau=0.0, end=100.0, grows_until=20.0) is None


@pytest.mark.parametrize("dt_out", [1.0, 2.0])
def test_the_front_rule_stops_when_the_footprint_stops_whatever_the_output_interval(dt_out):
    """The footprint stops growing at t = 2 s while 2 % of the volume moves on inside it at
    2 m/s (over the energy threshold's 1 % of the volume but under 1 % of the peak energy): the
    run stops one cell's travel at that speed later, 2 + 5 / 2 = 4.5 s (within one 0.25 s
    step), at output intervals of 1 s and 2 s alike (the rule of 5 output intervals stopped
    at 7 s and 12 s), with the footprint of a run to end_time."""
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=100.0, grows_until=2.0, dt_out=dt_out, v_creep=2.0, foot=foot)
    assert t is not None and 4.5 <= t <= 4.75
    assert foot == [2]  # the footprint the long run ends with (it stopped growing at 2 s)


def test_a_creeping_tail_that_cannot_move_a_cell_before_end_time_does_not_hold_the_front_rule():
    """A tail at a steady 0.3 m/s, end_time 100 s, the footprint (artificially) growing until
    t = 90 s: the tail moves 0.3 x (100 - t) < 5 m, less than a cell, once t > 100 - 16.7 =
    83.3 s, and the run stops at the first step after that (83.5 s), growth or not."""
    t = _run("energy_and_front", tau=0.0, end=100.0, grows_until=90.0)
    assert t is not None and 100.0 - 5.0 / 0.3 < t <= 100.0 - 5.0 / 0.3 + 0.25


def test_a_front_slower_than_the_bulk_holds_the_front_rule_open_until_it_stops():
    """The Trondheim rack's case: 2 % of the volume moves on at 2 m/s inside the deposit (a
    window of 5 / 2 = 2.5 s) while the front decelerates, the footprint gaining a cell at
    t = 0, 1, 2, 2.5, 3.5, 6.5 and 10 s (gaps 0.5, 1, 3 and 3.5 s counted at every step from
    t = 2 s, where the energy falls under 10 x its threshold). The window of the fastest 1 % alone stops at 3.5 + 2.5 = 6 s, one growth short
    of the long run's 7 cells (it fails here); 4 times the longest gap seen (FRONT_GAPS) holds
    the run open over each gap and stops it 4 x 3.5 = 14 s after the last growth, at 24 s
    (within one 0.25 s step), with the long run's footprint."""
    grows = [0.0, 1.0, 2.0, 2.5, 3.5, 6.5, 10.0]
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=100.0, v_creep=2.0, foot=foot, grows_at=grows)
    assert t is not None and 24.0 <= t <= 24.25
    assert foot == [len(grows)]


def test_the_gaps_of_a_flow_still_over_the_energy_threshold_do_not_hold_the_front_rule():
    """The incline's case: from 2 s to 25 s the flow has 4 % of its peak energy (the footprint
    is counted at every step, under 10 x the 1 % threshold, but the gate is shut), its
    footprint gaining a cell at 20, 20.5 and 21 s after a gap of 18 s; then 2 % of the volume
    moves on at 2 m/s (a window of 2.5 s). The gaps count from the last one before the gate
    (0.5 s, 4 x 0.5 = 2 s), so the run stops as the gate opens (25 s, 4 s after the last
    growth); the 18 s gap (4 x 18 = 72 s) would have held it to 93 s."""
    grows = [0.0, 1.0, 2.0, 20.0, 20.5, 21.0]
    foot: list = []
    t = _run("energy_and_front", tau=0.0, end=100.0, v_creep=2.0, foot=foot, grows_at=grows, t_mid=25.0)
    assert t is not None and 25.0 <= t <= 25.25
    assert foot == [len(grows)]
