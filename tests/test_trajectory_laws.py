"""Reference trajectories (degree 5) and the algebra of the control laws."""
import numpy as np
import pytest

from maglev_control.laws import LAWS, ControllerStage, Gains, input_scale, ultra_local_law
from maglev_control.trajectory import Trajectory


def test_rest_to_rest_quintic():
    tr = Trajectory.from_segments([5.5e-3] * 3, [[(0.0, 2.0, 2e-3)]] * 3)
    y, yd, ydd = tr(np.array([0.0, 1.0, 2.0, 3.0]))
    np.testing.assert_allclose(y[:, 0], [5.5e-3, 3.75e-3, 2e-3, 2e-3], atol=1e-15)
    np.testing.assert_allclose(yd[[0, 2, 3], 0], 0, atol=1e-15)
    np.testing.assert_allclose(ydd[[0, 2, 3], 0], 0, atol=1e-15)
    assert yd[1, 0] == pytest.approx(15 / 8 * -3.5e-3 / 2.0, rel=1e-12)  # peak speed 15/8 d / T


def test_per_channel_transitions_are_exact_on_shared_waypoints():
    segs = [[(0.0, 0.4, 2.4e-3)], [(0.0, 0.25, 1.6e-3)], [(0.1, 0.5, 2.3e-3)]]
    tr = Trajectory.from_segments([2e-3] * 3, segs)
    t = np.linspace(0, 0.7, 701)
    y, yd, ydd = tr(t)
    s = np.clip(t / 0.25, 0, 1)
    np.testing.assert_allclose(y[:, 1], 2e-3 - 0.4e-3 * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-15)
    s = np.clip((t - 0.1) / 0.5, 0, 1)
    np.testing.assert_allclose(ydd[:, 2], 0.3e-3 * (60 * s - 180 * s**2 + 120 * s**3) / 0.25, atol=1e-12)


def test_trajectory_derivatives_are_consistent():
    tr = Trajectory([0, 0.3, 1.0], [[0, 1, 2], [1, 0, 3], [2, 2, 2]], [[0, 0, 0], [1, -1, 0], [0, 0, 0]],
                    [[0, 0, 0], [0, 5, 0], [0, 0, 0]])
    t = np.linspace(0.01, 0.99, 50)
    h = 1e-6
    y1, _, _ = tr(t + h)
    y0, _, _ = tr(t - h)
    _, yd, _ = tr(t)
    np.testing.assert_allclose((y1 - y0) / (2 * h), yd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("bad", [dict(t=[0, 0], pos=[[0, 0, 0], [1, 1, 1]]), dict(t=[0, 1], pos=[[0, 0, 0]]),
                                 dict(t=[0, 1], pos=[[0, 0, np.nan], [1, 1, 1]])])
def test_trajectory_rejects_bad_waypoints(bad):
    with pytest.raises(ValueError):
        Trajectory(**bad)


def test_mbc_law_is_eq_7():
    """(7): v = y_r'' - c_D e' - c_P e - g - eta is the ultra-local law with b = 1 and f = g + eta."""
    e, ed, ydd_r, eta, g = 1e-5, -2e-3, 0.3, 0.7, 9.81
    v = ultra_local_law(ydd_r, e, ed, g + eta, 1.0, 5000.0, 195.0)
    assert v == pytest.approx(ydd_r - 195.0 * ed - 5000.0 * e - g - eta)


def test_mfc_laws_signs():
    """(17), (19), (21) have the input with a minus sign: F = (-y_r'' + k_p e + k_d e' + f) / gamma."""
    gains = Gains()
    e, ed, ydd_r, f = 1e-5, 0.0, 0.1, 12.0
    F = ultra_local_law(ydd_r, e, ed, f, gains.input_gain("F"), gains.kp, gains.kd)
    assert F == pytest.approx((-ydd_r + gains.kp * e + f) / gains.gamma_F)
    y = np.array([2e-3])
    b_i = gains.input_gain("i") * input_scale("i", y)
    assert b_i[0] == pytest.approx(-gains.gamma_i0 / 2.0)  # gamma_i0 / y with y in mm
    assert input_scale("i", [0.1e-3])[0] == pytest.approx(1 / 0.8)  # singularity guarded at 0.8 mm


def test_gains_and_law_validation():
    c = ControllerStage()
    with pytest.raises(ValueError, match="unknown law"):
        c.set_law("pid")
    assert c.law == "mbc"
    c.set_law("mfc_u")
    assert c.law == "mfc_u"
    with pytest.raises(ValueError, match="kd"):
        c.set_gains(kp=6000, kd=-1)
    assert c.gains.kp == 5000.0  # all or nothing
    c.set_gains(kp=6000)  # an integer literal works
    assert c.gains.kp == 6000.0 and set(LAWS) == {"mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i"}
