"""The paper's section 7.3 claims, over 100 Monte Carlo runs of scenario 4.

* Figure 14: the optimal (MDP) maneuver ends with a lower position RMSE than the
  random and the fixed ones.
* Figure 15: the CKF's position RMSE is not above the EKF's (each filter drives its
  own planner, as in ``bearingsonly reproduce``).

These are the only tests that run the full scenario over 100 runs (about two
minutes on two cores); they are what a reader of the paper checks first.
"""

from __future__ import annotations

import pytest

from bearingsonly.montecarlo import run_campaign
from bearingsonly.scenarios import resolve_scenario


@pytest.fixture(scope="module")
def scenario4(tmp_path_factory):
    result = run_campaign(
        resolve_scenario("scenario4"), runs=100, seed=0, workers=2,
        cases=[("mdp", "ckf"), ("random", "ckf"), ("fixed", "ckf"), ("mdp", "ekf")],
        out=tmp_path_factory.mktemp("scenario4"),
    )
    return {(c["strategy"], c["filter"]): c for c in result.summary["cases"]}


@pytest.mark.slow
def test_mdp_beats_random_and_fixed(scenario4):
    mdp = scenario4["mdp", "ckf"]["final_rmse_km"]
    assert mdp < scenario4["random", "ckf"]["final_rmse_km"]
    assert mdp < scenario4["fixed", "ckf"]["final_rmse_km"]


@pytest.mark.slow
def test_ckf_is_not_worse_than_ekf(scenario4):
    assert scenario4["mdp", "ckf"]["mean_rmse_km"] <= scenario4["mdp", "ekf"]["mean_rmse_km"]


@pytest.mark.slow
def test_no_keepout_violation_over_100_runs(scenario4):
    assert all(c["keepout_violations"] == 0 for c in scenario4.values())
