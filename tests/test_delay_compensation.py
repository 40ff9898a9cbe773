"""Control that accounts for its delays: the graph's blocks hold each command for M / f_s, and the laws' prediction
over a horizon tau (controller.predict_horizon, s; laws.ControllerStage.predict_horizon) takes it into account. Off
(tau = 0) it is the paper's law, bit for bit."""
import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from maglev_bringup import config as configuration
from maglev_bringup.offline.simulation import simulate
from maglev_bringup.results.metrics import evaluate_log
from maglev_bringup.scenarios import load
from maglev_control.laws import ControllerStage, predicted_error
from maglev_control.layout import EST_SIZE, G_S, MBC_ETA, MBC_Y, MBC_YD, MFC_Y, MFC_YD, MFC_YDD
from maglev_control.stages import make_controller, predict_horizon


def test_the_prediction_is_the_second_order_taylor_polynomial():
    e, ed = predicted_error(1e-6, 2e-3, -4.0, 1e-3)
    assert math.isclose(e, 1e-6 + 2e-3 * 1e-3 - 0.5 * 4.0 * 1e-6, rel_tol=1e-12)
    assert math.isclose(ed, 2e-3 - 4.0 * 1e-3, rel_tol=1e-12)
    assert predicted_error(1e-6, 2e-3, -4.0, 0.0) == (1e-6, 2e-3)


def _step(stage, est):
    return stage.step_vector(1.0, np.full(3, 2e-3), est, 0.004, True)


def test_a_horizon_moves_the_mfc_input_by_the_predicted_error_and_zero_is_the_paper_law():
    est = np.zeros(EST_SIZE)
    est[MFC_Y:MFC_Y + 3] = 2.01e-3  # 10 um below the reference
    est[MFC_YD:MFC_YD + 3] = 1e-3  # moving on at 1 mm/s
    est[MFC_YDD:MFC_YDD + 3] = 9.81
    paper = _step(ControllerStage(law="mfc_v"), est)
    zero = _step(ControllerStage(law="mfc_v", predict_horizon=0.0), est)
    np.testing.assert_array_equal(zero.values, paper.values)
    tau = 0.5e-3
    ahead = _step(ControllerStage(law="mfc_v", predict_horizon=tau), est)
    kp, kd = 5000.0, 195.0
    # v = y_r'' - kp e - kd e' - f_hat (gamma_v = 1): the prediction adds -kp (e' tau + e'' tau^2/2) - kd e'' tau
    shift = -kp * (1e-3 * tau + 0.5 * 9.81 * tau ** 2) - kd * 9.81 * tau
    np.testing.assert_allclose(ahead.values - paper.values, shift, rtol=1e-9)
    np.testing.assert_array_equal(ahead.e_hat, paper.e_hat)  # the logged error is the estimate's, not predicted


def test_the_horizon_is_given_in_seconds_at_every_block_size():
    assert predict_horizon({"fs": 32000.0, "block_size": 32, "predict_horizon": 0.5e-3}) == 0.5e-3
    assert predict_horizon({"fs": 32000.0, "block_size": 32}) == 0.0  # absent: the paper's law
    assert make_controller({"block_size": 16, "predict_horizon": 2e-3}).predict_horizon == 2e-3
    assert make_controller({"block_size": 64, "predict_horizon": 2e-3}).predict_horizon == 2e-3


@pytest.mark.parametrize("bad", [-1e-3, math.inf, math.nan])
def test_a_bad_horizon_is_refused_with_the_reason(bad):
    with pytest.raises(ValueError, match="predict_horizon must be a finite number of seconds >= 0"):
        ControllerStage(predict_horizon=bad)


def test_the_default_configuration_holds_every_law_at_the_graphs_block_size():
    """A short lift-off and hover for each law at the graph's M with the shipped parameters file."""
    cfg = configuration.load()
    M = int(cfg["plate_sim"]["block_size"])
    short = replace(load("vertical"), duration=2.5)
    for law in ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i"):
        log = simulate(short, law=law, block=M).arrays()
        after = log["t"] > 2.0
        assert np.all(np.isfinite(log["e_hat"][after])), law
        assert np.abs(log["e_hat"][after]).max() < 200e-6, (law, np.abs(log["e_hat"][after]).max())


def test_the_options_off_give_the_trajectories_recorded_before_them():
    """predict_model off, the gains and the observer's low-pass of aa0f938: its trajectories, bit for bit."""
    data = Path(__file__).with_name("data")
    spec = importlib.util.spec_from_file_location("record_delay_off", data / "record_delay_off.py")
    recorder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recorder)
    recorded = np.load(data / "delay_off.npz")
    now = recorder.record()
    assert set(now) == set(recorded.files)
    for name, e_hat in now.items():
        np.testing.assert_array_equal(e_hat, recorded[name], err_msg=name)


def _hover_estimates():
    est = np.zeros(EST_SIZE)
    est[MFC_Y:MFC_Y + 3] = 2.01e-3  # 10 um below the reference
    est[MFC_YD:MFC_YD + 3] = 1e-3
    est[MFC_YDD:MFC_YDD + 3] = 9.81
    est[G_S:G_S + 3] = 0.5  # the differentiators' v, delayed: f_hat = 9.81 - 0.5 for MFC-v (gamma_v = 1)
    return est


def test_the_model_prediction_predicts_with_f_hat_plus_b_times_the_command_already_sent():
    est, tau, kp, kd = _hover_estimates(), 2e-3, 5000.0, 195.0
    taylor = _step(ControllerStage(law="mfc_v", predict_horizon=tau), est)
    stage = ControllerStage(law="mfc_v", predict_horizon=tau, predict_model=True)
    first = _step(stage, est)  # nothing sent yet: the differentiators' y''_hat, as without the model
    np.testing.assert_array_equal(first.values, taylor.values)
    np.testing.assert_array_equal(stage.last_command, [0.0, *first.values])  # v is input choice 0
    second = _step(stage, est)
    ydd = (9.81 - 0.5) + 1.0 * first.values  # f_hat + b u with the command held over the horizon
    e, ed = 10e-6 + 1e-3 * tau + 0.5 * ydd * tau ** 2, 1e-3 + ydd * tau
    np.testing.assert_allclose(second.values, -kp * e - kd * ed - (9.81 - 0.5), rtol=1e-12)
    np.testing.assert_array_equal(second.e_hat, first.e_hat)  # the logged error is the estimate's
    # the MBC's own model (9): y'' = g + eta_hat + v
    mbc = ControllerStage(law="mbc", predict_horizon=tau, predict_model=True)
    est[MBC_Y:MBC_Y + 3], est[MBC_YD:MBC_YD + 3], est[MBC_ETA:MBC_ETA + 3] = 2.01e-3, 1e-3, -9.0
    v1 = _step(mbc, est).values
    ydd = 9.81 - 9.0 + v1
    e, ed = 10e-6 + 1e-3 * tau + 0.5 * ydd * tau ** 2, 1e-3 + ydd * tau
    np.testing.assert_allclose(_step(mbc, est).values, -kp * e - kd * ed - (9.81 - 9.0), rtol=1e-12)


def test_a_command_of_another_input_choice_or_the_model_off_predicts_with_the_differentiators():
    est, tau = _hover_estimates(), 2e-3
    taylor = _step(ControllerStage(law="mfc_F", predict_horizon=tau), est)
    stage = ControllerStage(law="mfc_F", predict_horizon=tau, predict_model=True)
    stage.last_command[:] = (0.0, 1.0, 2.0, 3.0)  # a v (of the MBC before a switch): not the law's F~
    np.testing.assert_array_equal(_step(stage, est).values, taylor.values)
    assert stage.last_command[0] == 1.0  # now its own F~
    stage.predict_model = False  # off: nothing remembered
    np.testing.assert_array_equal(stage.last_command, [-1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(_step(stage, est).values, taylor.values)
    assert stage.last_command[0] == -1.0
    on = make_controller({"block_size": 32, "predict_horizon": 2e-3, "predict_model": True})
    assert on.predict_model and on.predict_horizon == 2e-3
    assert not make_controller({"block_size": 32}).predict_model


def test_the_command_already_sent_is_part_of_the_stages_record():
    stage = ControllerStage(law="mfc_v", predict_horizon=1e-3, predict_model=True)
    _step(stage, _hover_estimates())
    record = stage.checkpoint()
    other = ControllerStage(law="mfc_v", predict_horizon=1e-3, predict_model=True)
    other.restore(record)
    np.testing.assert_array_equal(other.last_command, stage.last_command)
    assert other.last_command is not record.last


@pytest.mark.parametrize("law", ["mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i"])
def test_the_default_configuration_holds_the_multiplicative_fault_at_the_graphs_block_size(law):
    """Table 3's multiplicative fault (+40 % on i_1) at the graph's M with the shipped file: stable (the cell that
    the notch's lag and the graph's delays lost before the prediction with the laws' own models)."""
    cfg = configuration.load()
    scenario = load("actuator_multiplicative")
    metrics = evaluate_log(simulate(scenario, law=law, block=int(cfg["plate_sim"]["block_size"])), scenario)
    assert metrics.stable, (law, metrics.verdict, metrics.rms_um)


def test_warming_the_kernels_sends_no_command():
    """The node warms its stage before the first block: that step's command is not one the plate gets."""
    stage = ControllerStage(law="mbc", predict_horizon=1e-3, predict_model=True)
    stage.warm()
    np.testing.assert_array_equal(stage.last_command, [-1.0, 0.0, 0.0, 0.0])


def test_per_sample_commands_predict_each_sample_with_the_laws_own_model():
    """Option 2b: M inputs per command; row 0 is the held command at the first sample's horizon, each next row
    acts on the state one sample further, driven by the row before through y'' = f_hat + b u."""
    est, tau, M, fs, kp, kd = _hover_estimates(), 2e-3, 8, 32000.0, 5000.0, 195.0
    stage = ControllerStage(law="mfc_v", predict_horizon=tau, predict_model=True, samples=M, fs=fs)
    first = tau - 0.5 * (M - 1) / fs  # the block's mean horizon is tau
    assert stage.first_horizon == first
    held = ControllerStage(law="mfc_v", predict_horizon=first, predict_model=True)
    cmd = _step(stage, est)
    np.testing.assert_array_equal(cmd.samples[0], _step(held, est).values)
    np.testing.assert_array_equal(cmd.values, cmd.samples[0])
    np.testing.assert_array_equal(stage.last_command, [0.0, *cmd.samples[-1]])  # the block's last input is kept
    # rows 1..M-1 by the recurrence, from the state predicted `first` ahead (nothing sent before: y''_hat)
    f_hat, dt = 9.81 - 0.5, 1.0 / fs
    e, ed = predicted_error(10e-6, 1e-3, 9.81, first)
    for j in range(M):
        u = -kp * e - kd * ed - f_hat
        np.testing.assert_allclose(cmd.samples[j], u, rtol=1e-12)
        edd = f_hat + u
        e, ed = e + ed * dt + 0.5 * edd * dt * dt, ed + edd * dt
    assert make_controller({"block_size": 16, "per_sample": True}).samples == 16
    assert make_controller({"block_size": 16}).samples == 1
    assert ControllerStage(predict_horizon=0.1e-3, samples=32).first_horizon == 0.0  # never negative


def test_per_sample_commands_land_with_no_current_on_every_sample():
    stage = ControllerStage(law="mfc_v", predict_horizon=2e-3, predict_model=True, samples=4)
    cmd = stage.step_vector(1.0, np.full(3, 2e-3), _hover_estimates(), 0.004, False, "test")
    assert cmd.law == "land"
    np.testing.assert_array_equal(cmd.samples, np.zeros((4, 3)))


def test_per_sample_commands_hold_every_law_at_the_graphs_block_size():
    """A short lift-off and hover for each law at the graph's M with the shipped file and per_sample on."""
    cfg = configuration.load()
    cfg["controller"]["per_sample"] = True
    M = int(cfg["plate_sim"]["block_size"])
    short = replace(load("vertical"), duration=2.5)
    for law in ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i"):
        log = simulate(short, law=law, cfg=cfg, block=M).arrays()
        after = log["t"] > 2.0
        assert np.all(np.isfinite(log["e_hat"][after])), law
        assert np.abs(log["e_hat"][after]).max() < 200e-6, (law, np.abs(log["e_hat"][after]).max())
