"""Robustness campaigns: one loop per cell, reused run after run; results
that do not depend on the order of the runs, the batching or the cluster."""

import numpy as np
import pytest

from armstack.experiments import campaign
from armstack.experiments.campaign import batches, campaign_specs, run_campaign, run_one, scenario_at

pytestmark = pytest.mark.drake


def test_batches_group_runs_by_cell_in_spec_order():
    specs = campaign_specs(["balance"], ["PD", "LQR"], [0.0, 0.5], 3, seed=1, duration=0.1)
    assert batches(specs) == [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11]]
    assert batches(specs, 2) == [[0, 1], [2], [3, 4], [5], [6, 7], [8], [9, 10], [11]]
    shuffled = [specs[i] for i in (5, 0, 3, 1)]
    assert batches(shuffled) == [[0, 2], [1, 3]]  # cells (PD, 0.5) then (PD, 0.0)


def test_a_cells_loop_is_built_once_and_runs_do_not_depend_on_their_order():
    specs = campaign_specs(["balance"], ["PD", "iLQR+TVLQR"], [0.0, 0.75], 3, seed=5, duration=0.5)
    forward = [run_one(s) for s in specs]
    backward = [run_one(s) for s in reversed(specs)][::-1]
    assert forward == backward
    loops = {id(campaign.cell_loop(s["task"], s["controller"], s["level"])) for s in specs}
    assert len(loops) == 4  # one per (controller, level) cell
    # The noise seed of each run is its own: the runs of a noisy cell differ.
    noisy = [r["worst_error_rad"] for r in forward if r["level"] == 0.75 and r["controller"] == "PD"]
    assert len(set(noisy)) == 3


def test_scenario_at_level_zero_is_the_fault_free_world():
    arm = campaign.task_arm("balance")
    calm = scenario_at(0.0, arm, seed=3)
    assert calm.noise_seed == 3 and not np.any(calm.noise_std) and calm.dropout_probability == 0
    assert calm.delay_steps == 0 and not np.any(calm.friction) and calm.payload is None and calm.disturbances == ()
    severe = scenario_at(1.0, arm, seed=3)
    np.testing.assert_allclose(np.abs(severe.disturbances[0].tau), 0.3 * arm.torque_limits)


def test_unknown_task_or_controller_names_the_choices():
    with pytest.raises(ValueError, match="unknown task 'dance'; expected one of hold, balance"):
        run_one({"task": "dance", "controller": "PD", "level": 0.0, "seed": 0})
    with pytest.raises(ValueError, match="unknown controller 'PDD'; expected one of PD, LQR, iLQR"):
        run_one({"task": "balance", "controller": "PDD", "level": 0.0, "seed": 0})


@pytest.mark.slow
def test_dask_campaign_equals_serial_run_by_run():
    specs = campaign_specs(["balance"], ["PD", "LQR"], [0.0, 0.5], 2, seed=3, duration=0.5)
    serial = run_campaign(specs, serial=True, progress=False)
    assert serial == [run_one(s) for s in specs]
    for batch in (None, 1):  # a task per cell, or a cell spread over the workers
        assert run_campaign(specs, workers=2, progress=False, batch=batch) == serial
    assert all(r["plant_torque_violations"] == 0 for r in serial)


def test_a_campaign_off_a_terminal_prints_plain_progress_lines(monkeypatch, capsys):
    """Piped or logged (stderr not a terminal), a campaign says how far it is,
    every INTERVAL_S seconds (5 s; 0 here, so every run), on stderr."""
    from armstack.models import progress

    monkeypatch.setattr(progress, "INTERVAL_S", 0.0)
    specs = campaign_specs(["balance"], ["PD", "LQR"], [0.0], 1, seed=1, duration=0.1)
    run_campaign(specs, serial=True, progress=True)
    out, err = capsys.readouterr()
    assert "runs: 1/2 (50 %)" in err and "runs: 2/2 (100 %)" in err and "s elapsed" in err, err
    assert "runs:" not in out
