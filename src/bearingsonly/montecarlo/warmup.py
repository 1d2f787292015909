"""Warm worker processes: the compiled kernels loaded once, in the forkserver.

The local pool's workers are forked from a forkserver
(:func:`~bearingsonly.montecarlo.executors.new_pool`), which imports this module before it
forks any of them. Every compiled kernel of the package (numba, ``cache=True``) is
loaded from its on-disk cache on its first call in a process: measured at 1.3 s for
the first run of a fresh process on scenario 4 (nine cases, 2-core AMD EPYC), paid
again by every worker of every campaign (``reproduce`` runs fifteen). Importing this
module flies a few decisions of every kind of case in the server instead, so that
every worker forked from it starts with the kernels in memory.

The warm-up changes no result: it draws from its own generators, and every run of a
campaign seeds its own (:func:`~bearingsonly.montecarlo.runs.run_seed`). It is an
optimisation only: should a case fail here, the failure is left to the campaign, which
reports it with the run and case named.
"""

from __future__ import annotations

import contextlib

from bearingsonly.montecarlo.runs import run_one
from bearingsonly.scenarios import resolve_scenario

__all__ = ["WARM_STEPS", "warm"]

#: Decisions flown per warm-up case.
WARM_STEPS = 3

_STRATEGIES = ("mdp", "greedy", "dopt", "perpendicular", "random", "fixed", "oracle")

# (built-in, filters): a static target, a moving one among threats with every Gaussian
# filter, several targets and a mission; the kernels specialise on the state size and
# on these paths.
_WARM = (
    ("scenario1", ("ckf",)),
    ("scenario4", ("ckf", "ukf", "ekf")),
    ("three_targets", ("ckf",)),
    ("scenario4_goal", ("ckf",)),
)


def warm() -> None:
    """Fly :data:`WARM_STEPS` decisions of every strategy on a few built-ins (module notes)."""
    for name, filters in _WARM:
        base = resolve_scenario(name)
        scenario = base.model_copy(update={"duration_s": WARM_STEPS * base.dt_s})
        cases = [(s, f) for f in filters for s in _STRATEGIES]
        with contextlib.suppress(Exception):
            run_one(scenario, cases, 0, 0)


warm()
