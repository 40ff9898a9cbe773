"""Stages own their state: each stage's checkpoint is one record, and a loop resumed from it continues to the bit.

The closed loop's record (offline.simulation.LoopState) is the records of its five stages and what the loop
carries between them; maglev_common.state flattens its continuous part into one vector (what a linearisation
perturbs).
"""
import pickle
import numpy as np
import pytest

from maglev_bringup import config as configuration
from maglev_bringup.offline.simulation import ClosedLoop, Log
from maglev_bringup.scenarios import load
from maglev_common.state import field_slices, flatten, unflatten
from maglev_control.laws import LAWS
from maglev_plant_sim.plate import Plate, limit_command


def _loop(M: int, law: str) -> ClosedLoop:
    cfg = {node: {**values, "block_size": M} for node, values in configuration.load().items()}
    cfg["controller"]["law"] = law
    loop = ClosedLoop(cfg)
    loop.stages.controller.set_reference(load("vertical").trajectory())
    return loop


def _run(loop: ClosedLoop, steps: int) -> dict:
    log = Log(steps)
    loop.steps(steps, log)
    return log.arrays()


@pytest.mark.parametrize("M,law", [(32, "mbc"), (32, "mfc_F"), (1, "mfc_v")])
def test_a_run_resumed_from_a_hovering_checkpoint_continues_as_the_run_without_the_pause(M, law):
    """Checkpoint in the hover (after the lift-off), then continue two ways: the same loop, and a new loop
    built from the same parameters and restored from the pickled record. The trajectories agree to 1e-12."""
    hover, after = (int(3.0 * 32000 / M), int(0.5 * 32000 / M))
    a = _loop(M, law)
    a.step()
    a.steps(hover, Log(hover))
    record = pickle.loads(pickle.dumps(a.checkpoint()))
    assert np.all(a.stages.plate.gaps < 5.2e-3) and np.all(a.stages.plate.gaps > 0.8e-3), "lifted when checkpointed"
    straight = _run(a, after)

    b = _loop(M, law)
    b.restore(record)
    resumed = _run(b, after)
    for key in ("t", "y", "y_hat", "currents", "coil", "gaps"):
        np.testing.assert_allclose(resumed[key], straight[key], rtol=0, atol=1e-12, err_msg=key)
    np.testing.assert_array_equal(resumed["law"], straight["law"])


def test_a_checkpoint_is_a_copy_that_later_steps_do_not_change():
    loop = _loop(32, "mfc_v")
    loop.step()
    loop.steps(10, Log(10))
    record = loop.checkpoint()
    before = flatten(record).copy()
    loop.steps(10, Log(10))
    np.testing.assert_array_equal(flatten(record), before)
    assert not np.array_equal(flatten(loop.checkpoint()), before)


def test_every_stage_has_a_record_and_the_flat_vector_round_trips():
    loop = _loop(32, LAWS[0])
    loop.step()
    record = loop.checkpoint()
    assert record._fields == ("k", "currents", "applied", "plate", "sensor", "estimator", "controller", "allocator")
    x = flatten(record)
    slices = field_slices(record)
    assert slices["plate.x"].stop - slices["plate.x"].start == 12  # gaps, rates, coil currents
    assert slices["currents"].stop - slices["currents"].start == 4
    np.testing.assert_array_equal(x[slices["plate.x"]], loop.stages.plate.state)
    y = x + 1e-9
    back = unflatten(record, y)
    np.testing.assert_array_equal(flatten(back), y)
    assert back.plate.n == record.plate.n and back.controller.law == record.controller.law  # the discrete part
    with pytest.raises(ValueError, match="continuous entries"):
        unflatten(record, np.zeros(x.size + 1))


def test_restoring_a_perturbed_state_moves_the_next_step():
    """What a numerical linearisation does: restore a record with one entry moved, step, read the state."""
    loop = _loop(32, "mbc")
    loop.step()
    loop.steps(50, Log(50))
    record = loop.checkpoint()
    gap = field_slices(record)["plate.x"].start  # h_1
    x0 = flatten(record)

    def step_from(x):
        loop.restore(unflatten(record, x))
        loop.steps(1, Log(1))
        return flatten(loop.checkpoint())

    base, moved = step_from(x0), step_from(x0 + np.eye(x0.size)[gap] * 1e-7)
    assert np.isfinite(moved).all() and not np.array_equal(base, moved)
    np.testing.assert_array_equal(step_from(x0), base)  # restore, step: the same bits every time


def test_the_plate_command_and_the_compiled_loop_share_one_clamp():
    """The driver's limits are one kernel (plate.limit_command), called by Plate.command and the compiled loop."""
    plate = Plate()
    out = np.empty(4)
    limit_command(np.array([-1.0, 0.5, 99.0, 3.0]), plate.truth.i_min, plate.truth.i_max, out)
    np.testing.assert_array_equal(plate.command([-1.0, 0.5, 99.0, 3.0]), out)
    assert out[0] == plate.truth.i_min and out[2] == plate.truth.i_max
