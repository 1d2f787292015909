"""The ``scripted`` strategy: fly the scenario's ``[observer] legs``.

The literature's filter benchmarks fix the observer's path (e.g. two legs with
one maneuver) so that filters can be compared on the same bearings; this
strategy flies such a script. Each leg's course is held for its number of steps;
the course change between two legs is flown in one step whatever
``max_turn_deg`` says (the script, not the action set, decides). Without legs it
holds the course it starts with.

Like every strategy it flies only feasible legs (clear of every keep-out radius,
with a clear continuation, and with a ``[mission]`` the goal still reachable:
:func:`~bearingsonly.planning.strategies.allowed_actions`):
when the scripted course is not, it takes the feasible action nearest to it (as
:class:`~bearingsonly.planning.strategies.FixedStrategy` does), or
:func:`~bearingsonly.planning.strategies.escape_action` when none is feasible.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from bearingsonly.models.observer import observer_step
from bearingsonly.planning.mdp import PlanningProblem
from bearingsonly.planning.mission import reachable, standoff_detour_km
from bearingsonly.planning.strategies import (
    SAFETY_LOOKAHEAD,
    Decision,
    DecisionContext,
    _viability,
    allowed_actions,
    escape_action,
    standoff_discs,
    with_discs,
)
from bearingsonly.threats import leg_feasible
from bearingsonly.units import wrap_angle

__all__ = ["SCRIPTED_ACTION", "ScriptedStrategy", "scripted_course"]

#: Action index recorded for a scripted course outside the action set.
SCRIPTED_ACTION = -1

# A scripted turn equal to an action's (to this tolerance, rad) is reported as that action.
_SAME_TURN = 1e-12


def scripted_course(legs: Sequence[tuple[float, int]], step: int) -> float | None:
    """Course (rad) of the leg flown from step ``step`` to ``step + 1``; None past the script.

    Parameters
    ----------
    legs : sequence of (course, steps)
        Courses (rad, counter-clockwise from east) and their durations in steps,
        as :meth:`bearingsonly.config.Scenario.observer_legs` gives them.
    step : int
        Mission step of the decision.
    """
    end = 0
    for course, steps in legs:
        end += steps
        if step < end:
            return course
    return None


class ScriptedStrategy:
    """Fly ``legs`` (see the module notes); hold the current course past them."""

    name = "scripted"

    def __init__(
        self, problem: PlanningProblem, legs: Sequence[tuple[float, int]] = ()
    ) -> None:
        self.problem = problem
        self.legs = tuple((float(c), int(s)) for c, s in legs)

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        start = time.perf_counter()
        p = self.problem
        goal = scripted_course(self.legs, ctx.step)
        goal = ctx.course if goal is None else goal
        turn = float(wrap_angle(goal - ctx.course))
        feasible = allowed_actions(ctx, p)
        same = np.flatnonzero(np.abs(p.actions - turn) <= _SAME_TURN)
        if same.size:
            if feasible[same[0]]:
                return Decision(int(same[0]), time.perf_counter() - start)
        else:
            # A turn outside the action set: the same tests as allowed_actions, its
            # leg clear and a clear continuation from where it ends, of the keep-out
            # radii and (with a mission) of the stand-off discs, and the goal still
            # reachable from that end.
            end = observer_step(ctx.observer_xy, goal, p.speed, p.dt)
            m = p.mission
            discs, _, radius = standoff_discs(ctx, p) if m is not None else ([], None, 0.0)
            reach = (
                m is None or ctx.goal_reached
                or bool(reachable(m, end, goal, (ctx.step + 1) * p.dt, p.speed, p.dt,
                                  p.max_turn, standoff_detour_km(radius)))
            )
            keep = with_discs(p.reward.threats, discs)
            if reach and bool(np.all(leg_feasible(ctx.observer_xy, end, keep))) and (
                _viability(end, goal, p, SAFETY_LOOKAHEAD - 1, discs)[0].any()
            ):
                return Decision(SCRIPTED_ACTION, time.perf_counter() - start, course=goal)
        # The script would enter a keep-out radius: the feasible action nearest to it.
        miss = np.abs(wrap_angle(ctx.course + p.actions - goal))
        order = np.lexsort((np.abs(p.actions), np.round(miss, 12)))
        ok = order[feasible[order]]
        action = int(ok[0]) if ok.size else escape_action(ctx.observer_xy, ctx.course, p)
        return Decision(action, time.perf_counter() - start)
