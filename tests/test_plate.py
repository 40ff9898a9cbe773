"""Tests of the simulated plate (maglev_plant_sim.plate, .truth, .faults)."""
import math
import time

import numpy as np
import pytest

from maglev_common.model import MagnetModel, PlateModel
from maglev_plant_sim.faults import Fault, FaultSchedule
from maglev_plant_sim.plate import Plate
from maglev_plant_sim.truth import SADDLE, TruthParameters

FS = 32000.0
TS = 1.0 / FS
SAD = np.array(SADDLE)  # sign(x y) at corners 1..4


def quiet(**kw):
    """Default truth (with model error and bending) but noise-free sensors."""
    return TruthParameters(noise_std=0.0, quant=0.0, **kw)


def saddle_forces_currents(plate, gap, dF):
    """Currents that add dF * sign(x y) ... of force to the hover forces at gap."""
    tp = plate.truth
    h, i0 = plate.hover_state(gap)
    F = plate.magnet_forces(i0, h) - dF * SAD
    F0 = F / (1.0 - F / tp.f_sat)
    d = np.array(tp.d0_true) + np.array(tp.d1_true) * h
    return d * np.sqrt(F0)


def peak_frequency(x, fs=FS, lo=300.0):
    x = np.asarray(x) - np.mean(x)
    n = 1 << 18
    X = np.abs(np.fft.rfft(x * np.hanning(len(x)), n))
    w = np.fft.rfftfreq(n, 1.0 / fs) * 2 * np.pi
    sel = w > lo
    return w[sel][np.argmax(X[sel])]


# --------------------------------------------------------------------- truth
def test_truth_defaults_roundtrip_and_unknown_keys():
    tp = TruthParameters()
    assert TruthParameters.from_dict(tp.to_dict()) == tp
    # model error is real: mass +2 %, inertias +-3 %, force-law errors spread
    assert tp.m_true == pytest.approx(4.69 * 1.02)
    assert tp.Jx_true == pytest.approx(5.13e-2 * 1.03)
    assert tp.Jy_true == pytest.approx(8.19e-2 * 0.97)
    assert len(set(tp.d_err)) == 4 and max(abs(e) for e in tp.d_err) <= 0.05
    with pytest.raises(ValueError, match="massx"):
        TruthParameters.from_dict({"massx": 1.0, "m": 4.0})
    with pytest.raises(ValueError, match="tau_i"):
        TruthParameters(tau_i=-1.0)
    with pytest.raises(ValueError, match="d_err"):
        TruthParameters.from_dict({"d_err": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError):
        TruthParameters(noise_std=float("nan"))
    t2 = TruthParameters.from_dict({"d_err": [0.01, 0.0, 0.0, 0.0], "m_err": 0.0})
    assert t2.d_err == (0.01, 0.0, 0.0, 0.0) and t2.m_true == 4.69


# ---------------------------------------------------------------- eq. (1)
def test_truth_equal_to_model_reproduces_eq1():
    pm, mm = PlateModel(), MagnetModel()
    plate = Plate(TruthParameters.ideal())
    rng = np.random.default_rng(3)
    gvec = np.array([pm.g, 0.0, 0.0])
    for _ in range(20):
        h = rng.uniform(1.0e-3, 5.0e-3, 4)
        # a rigid plate: project the gaps onto a plane through the magnet corners
        h[3] = h[1] + h[2] - h[0]
        if np.any(h < 0.8e-3) or np.any(h > 5.4e-3):
            continue
        plate.set_state(h, np.zeros(4), rng.uniform(0.5, 4.0, 4))
        f = plate.forces
        np.testing.assert_allclose(f, mm.force(plate.currents, plate.gaps), rtol=1e-13)
        ydd = plate.sensor_accelerations()
        np.testing.assert_allclose(ydd[:3], np.linalg.solve(pm.P, pm.B @ f - pm.m * gvec),
                                   rtol=1e-10, atol=1e-10)
        # rigid plate: redundant sensor 4 = y2 + y3 - y1, and h = K y (eq. 4)
        y = plate.sensors_true
        assert y[3] == pytest.approx(y[1] + y[2] - y[0], abs=1e-15)
        np.testing.assert_allclose(pm.K @ y[:3], plate.gaps, atol=1e-15)


def test_integrated_trajectory_follows_eq1():
    """Second differences of the simulated readings equal P^-1 (B f - m g)."""
    pm = PlateModel()
    plate = Plate(TruthParameters.ideal(), substeps=2)
    plate.set_state([2.0e-3, 2.2e-3, 1.9e-3, 2.1e-3], None, [1.9, 1.7, 1.9, 1.8])
    i_cmd = np.array([1.9, 1.7, 1.9, 1.8])
    ys, acc = [], []
    for _ in range(3):
        acc.append(plate.sensor_accelerations())
        ys.append(plate.step_block(i_cmd, 1)[0])
    ydd_fd = (ys[2] - 2 * ys[1] + ys[0]) / TS ** 2
    ref = np.linalg.solve(pm.P, pm.B @ plate.magnet_forces(i_cmd, plate.gaps) - pm.m * np.array([pm.g, 0, 0]))
    np.testing.assert_allclose(ydd_fd[:3], acc[1][:3], rtol=2e-3, atol=2e-3)
    np.testing.assert_allclose(ydd_fd[:3], ref, rtol=2e-2, atol=2e-2)


def test_default_truth_has_model_error_eta():
    """With the default truth, (1) with the model's P, B, d_j no longer holds: eta != 0."""
    pm, mm = PlateModel(), MagnetModel()
    plate = Plate(TruthParameters(bend_enabled=False))
    h, i = plate.hover_state(2e-3)
    plate.set_state(h, None, i)
    ydd = plate.sensor_accelerations()[:3]
    pred = np.linalg.solve(pm.P, pm.B @ mm.force(i, h) - pm.m * np.array([pm.g, 0, 0]))
    eta = ydd - pred
    assert np.all(np.abs(ydd) < 1e-9)
    assert np.max(np.abs(eta)) > 0.1  # m/s^2: a real disturbance


# ------------------------------------------------------------- rest / stops
def test_rest_on_screws_with_zero_current():
    plate = Plate(seed=1)
    assert np.all(plate.currents == 0.0) and plate.t == 0.0 and plate.n == 0
    np.testing.assert_allclose(plate.gaps, 5.5e-3, atol=1e-6)
    Y = plate.step_block([0, 0, 0, 0], 3200)
    assert Y.shape == (3200, 4)
    np.testing.assert_allclose(Y.mean(axis=0), 5.5e-3, atol=1e-6)
    assert 0.7e-6 < Y.std() < 1.3e-6  # sensor noise ~1 um
    np.testing.assert_allclose(plate.gaps, 5.5e-3, atol=1e-6)
    assert np.all(plate.gaps >= 5.5e-3)  # resting on the screws, not above
    assert plate.n == 3200 and plate.t == pytest.approx(0.1)
    # quantisation: readings on a 0.5 um grid
    np.testing.assert_allclose(Y / 0.5e-6, np.round(Y / 0.5e-6), atol=1e-6)


def test_magnet_faces_stop_the_plate():
    plate = Plate(quiet())
    plate.step_block([8, 8, 8, 8], 3200)
    assert np.all(plate.gaps < 0.0) and np.all(plate.gaps > -0.1e-3)  # stuck on the faces
    assert np.all(np.abs(plate.gap_rates) < 1e-3)


# --------------------------------------------------------- negative stiffness
def test_constant_hover_currents_are_unstable():
    plate = Plate(quiet())
    i_h = plate.set_hover(2e-3)
    assert np.max(np.abs(plate.gap_accelerations())) < 1e-9
    h0 = plate.gaps
    # negative magnetic stiffness: force grows when the gap shrinks
    assert np.all(plate.magnet_forces(i_h, h0 - 1e-6) > plate.magnet_forces(i_h, h0))
    for sign in (+1.0, -1.0):
        plate.set_state(h0 + sign * 1e-6, None, i_h)
        Y = plate.step_block(i_h, 1920)  # 60 ms
        dev = sign * (Y.mean(axis=1) - h0.mean())
        assert dev[-1] > 60e-6  # grew from 1 um to > 60 um
        assert np.all(np.diff(dev[::32]) > 0)  # monotonic divergence, same direction
        # growth rate of the heave mode ~ sqrt(sum k_neg / m)
        tp = plate.truth
        d = np.array(tp.d0_true) + np.array(tp.d1_true) * h0
        F = plate.magnet_forces(i_h, h0)
        k_neg = np.sum(2 * F * np.array(tp.d1_true) / d)
        t = np.arange(len(dev)) * TS
        sel = (t > 0.02) & (t < 0.045)
        rate = np.polyfit(t[sel], np.log(dev[sel]), 1)[0]
        assert rate == pytest.approx(math.sqrt(k_neg / tp.m_true), rel=0.15)


# ----------------------------------------------------------- current driver
def test_current_lag_time_constant():
    tp = quiet()
    plate = Plate(tp)
    got = []
    for _ in range(40):
        plate.step_block([2.0, 1.0, 0.0, 0.5], 1)
        got.append(plate.currents.copy())
    got = np.array(got)
    n = np.arange(1, 41)
    expect = np.outer(1.0 - np.exp(-n * TS / tp.tau_i), [2.0, 1.0, 0.0, 0.5])
    np.testing.assert_allclose(got, expect, atol=1e-12)
    # after one time constant 63.2 % of the step
    k = int(round(tp.tau_i / TS))  # 6.4 -> 6 samples
    assert got[k - 1, 0] / 2.0 == pytest.approx(1 - math.exp(-k * TS / tp.tau_i), abs=1e-12)


def test_current_saturation_0_to_8_A():
    plate = Plate(quiet())
    plate.step_block([12.0, -3.0, 8.0, 4.0], 320)
    i = plate.currents
    assert i[0] == pytest.approx(8.0, abs=1e-9) and i[0] <= 8.0
    assert i[1] == 0.0
    assert i[2] == pytest.approx(8.0, abs=1e-9)
    assert i[3] == pytest.approx(4.0, abs=1e-9)
    plate.faults.add(Fault("current_additive", 3, 0.4))  # 8 + 0.4 -> still 8
    plate.faults.add(Fault("current_additive", 4, -5.0))  # 4 - 5 -> 0
    assert plate.currents[2] == pytest.approx(8.0, abs=1e-9)
    assert plate.currents[3] == 0.0
    with pytest.raises(ValueError):
        plate.step_block([1.0, float("nan"), 0.0, 0.0], 1)
    with pytest.raises(ValueError):
        plate.step_block([1.0, 1.0, 1.0], 1)
    assert plate.step_block([0, 0, 0, 0], 0).shape == (0, 4)


# -------------------------------------------------------------------- faults
def _lockstep(plate, i_cmd, N):
    Y, I = [], []
    for _ in range(N):
        I.append(plate.currents.copy())
        Y.append(plate.step_block(i_cmd, 1)[0])
    return np.array(Y), np.array(I)


@pytest.mark.parametrize("kind,value", [("current_additive", 0.4), ("current_multiplicative", 0.4),
                                        ("magnet_loss", 0.0)])
def test_current_faults_take_effect_at_the_right_sample(kind, value):
    n0 = 37
    ref = Plate(quiet())
    i_h = ref.set_hover(2e-3)
    Yr, Ir = _lockstep(ref, i_h, 80)
    plate = Plate(quiet())
    plate.set_hover(2e-3)
    plate.faults.add(Fault(kind, 1, value, t_start=n0 * TS, t_end=70 * TS))
    Y, I = _lockstep(plate, i_h, 80)
    # currents: unchanged before n0, faulty on [n0, 70), back afterwards
    np.testing.assert_array_equal(I[:n0], Ir[:n0])
    expect = {"current_additive": Ir[n0:70, 0] + 0.4,
              "current_multiplicative": 1.4 * Ir[n0:70, 0],
              "magnet_loss": np.zeros(70 - n0)}[kind]
    np.testing.assert_allclose(I[n0:70, 0], expect, atol=1e-12)
    np.testing.assert_array_equal(I[n0:70, 1:], Ir[n0:70, 1:])
    np.testing.assert_allclose(I[70:], Ir[70:], atol=1e-12)
    # the reading of sample n0 is taken before the faulty current acts; n0 + 1 moves
    np.testing.assert_array_equal(Y[:n0 + 1], Yr[:n0 + 1])
    assert np.all(Y[n0 + 1] != Yr[n0 + 1])
    sign = -1.0 if kind == "magnet_loss" else 1.0  # more force: plate rises (gaps shrink)
    assert sign * (Yr[69, 0] - Y[69, 0]) > 0.0


def test_sensor_step_fault_on_raw_reading():
    n0 = 25
    plate = Plate(quiet())
    i_h = plate.set_hover(2e-3)
    plate.faults.add(Fault("sensor_step", 1, 0.2e-3, t_start=n0 * TS))
    ref = Plate(quiet())
    ref.set_hover(2e-3)
    Y = plate.step_block(i_h, 60)
    Yr = ref.step_block(i_h, 60)
    np.testing.assert_array_equal(Y[:n0], Yr[:n0])
    np.testing.assert_allclose(Y[n0:, 0] - Yr[n0:, 0], 0.2e-3, atol=1e-15)
    np.testing.assert_array_equal(Y[:, 1:], Yr[:, 1:])
    np.testing.assert_array_equal(plate.sensors_true, ref.sensors_true)  # plant untouched


def test_block_equals_lockstep_with_faults_and_noise():
    def make():
        p = Plate(seed=5)
        p.set_hover(2e-3)
        p.faults.add(Fault("current_additive", 2, 0.4, t_start=10 * TS))
        p.faults.add(Fault("current_multiplicative", 2, 0.4, t_start=20 * TS, t_end=50 * TS))
        p.faults.add(Fault("magnet_loss", 3, t_start=41 * TS))
        p.faults.add(Fault("sensor_step", 4, -0.2e-3, t_start=33 * TS))
        return p
    a, b = make(), make()
    i_cmd = a.hover_currents(2e-3)
    Ya = np.vstack([a.step_block(i_cmd, 32), a.step_block(i_cmd, 32)])
    Yb = np.vstack([b.step_block(i_cmd, 1) for _ in range(64)])
    np.testing.assert_array_equal(Ya, Yb)
    np.testing.assert_array_equal(a.gaps, b.gaps)


def test_fault_validation_and_schedule():
    with pytest.raises(ValueError, match="kind"):
        Fault("current_gain", 1, 0.1)
    with pytest.raises(ValueError, match="1..4"):
        Fault("sensor_step", 5, 0.1)
    with pytest.raises(ValueError, match="1..4"):
        Fault("sensor_step", 0, 0.1)
    with pytest.raises(ValueError, match="finite"):
        Fault("current_additive", 1, float("nan"))
    with pytest.raises(ValueError, match="finite"):
        Fault("current_additive", 1, 0.4, t_start=float("inf"))
    with pytest.raises(ValueError, match="t_end"):
        Fault("current_additive", 1, 0.4, t_start=1.0, t_end=0.5)
    fs = FaultSchedule()
    id1 = fs.add(Fault("current_additive", 1, 0.4, t_start=0.5))
    fs.add({"kind": "sensor_step", "channel": 1, "value": 0.2e-3})
    fs.add(Fault("magnet_loss", 2))
    assert id1 == 1 and len(fs) == 3
    assert [f.kind for f in fs.active(0.4)] == ["sensor_step", "magnet_loss"]
    assert len(fs.active(0.5)) == 3
    np.testing.assert_allclose(fs.apply_current(0.6, np.array([1.0, 1.0, 1.0, 9.0])), [1.4, 0.0, 1.0, 8.0])
    np.testing.assert_allclose(fs.apply_sensor(0.0, np.zeros(4)), [0.2e-3, 0, 0, 0])
    with pytest.raises(ValueError):
        fs.clear(kind="bogus")
    assert fs.clear(kind="current_additive") == 1
    assert fs.clear(channel=2) == 1
    assert fs.clear() == 1 and len(fs) == 0


# ----------------------------------------------------------------- noise
def test_noise_is_deterministic_per_seed():
    def run(seed):
        p = Plate(seed=seed)
        return np.vstack([p.step_block([1, 1, 1, 1], 32) for _ in range(10)])
    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert np.mean(a != c) > 0.5
    p = Plate(seed=7)
    first = np.vstack([p.step_block([1, 1, 1, 1], 32) for _ in range(10)])
    p.reset()
    again = np.vstack([p.step_block([1, 1, 1, 1], 32) for _ in range(10)])
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, a)
    # noise is the only difference between seeds: ~1 um Gaussian, independent per sensor
    diff = (a - c).ravel() / math.sqrt(2)
    assert 0.8e-6 < diff.std() < 1.2e-6


# --------------------------------------------------------------- bending mode
def test_bending_mode_at_942_rad_s_after_force_step():
    plate = Plate(quiet())
    plate.set_hover(2e-3)
    y0 = plate.sensors_true
    i_step = saddle_forces_currents(plate, 2e-3, 2.0)  # +-2 N on the diagonals
    Y = plate.step_block(i_step, 1600)  # 50 ms
    sad = (Y - y0) @ SAD / 4.0  # rigid motion cancels in this combination
    w = peak_frequency(sad)
    assert w == pytest.approx(942.0, rel=0.01)
    amp = np.ptp(sad)
    assert 2e-6 < amp < 20e-6  # a few um for a force change of a few N
    # visible in all four sensors with the saddle sign pattern sign(x y)
    # (Fourier coefficient at the peak of each sensor, slow rigid drift removed)
    t = np.arange(len(Y)) * TS
    V = np.vander(t, 3)
    osc = Y - V @ np.linalg.lstsq(V, Y, rcond=None)[0]
    c = np.exp(-1j * w * t) @ osc
    ratio = c / (c @ SAD / 4.0)
    np.testing.assert_allclose(ratio.real, SAD, atol=0.15)  # same amplitude, saddle signs
    assert np.max(np.abs(ratio.imag)) < 0.2  # in phase (up to the rigid-drift leakage)
    # lightly damped: still ringing after 10 periods
    late = sad[int(0.04 * FS):] - np.mean(sad[int(0.04 * FS):])
    assert np.ptp(late) > 0.3 * amp
    # with the mode disabled the saddle combination is exactly zero
    rigid = Plate(quiet(bend_enabled=False))
    rigid.set_hover(2e-3)
    Yr = rigid.step_block(saddle_forces_currents(rigid, 2e-3, 2.0), 1600)
    assert np.max(np.abs(Yr @ SAD)) < 1e-12


# ---------------------------------------------------------------- integrator
def _pd_trajectory(substeps, T=0.2):
    """Plate lifted off the screws along a smooth reference (5.5 -> 2 mm in 0.1 s), then
    stepped up and tilted, by a stiff PD on the true gaps (lockstep, noise-free)."""
    plate = Plate(quiet(), substeps=substeps)
    i_h = plate.hover_currents(2e-3)
    out = []
    for n in range(int(round(T * FS))):
        t = n * TS
        s = min(t / 0.1, 1.0)
        ref = 5.5e-3 - 3.5e-3 * s ** 3 * (10 - 15 * s + 6 * s * s)
        ref = ref + (0.3e-3 if t > 0.13 else 0.0) + np.array([1, 1, -1, -1]) * (0.1e-3 if t > 0.16 else 0.0)
        i_cmd = i_h + 8000.0 * (plate.gaps - ref) + 40.0 * plate.gap_rates
        out.append(plate.step_block(i_cmd, 1)[0])
    return np.array(out)


def test_integration_converges():
    a, b = _pd_trajectory(1), _pd_trajectory(2)
    assert np.ptp(a) > 2e-3  # a real trajectory: lift-off 5.5 -> 2 mm, steps, tilt
    assert np.max(np.abs(a - b)) < 1e-9


def test_speed_benchmark():
    plate = Plate()
    i = np.full(4, 1.0)
    plate.step_block(i, 32)
    n_blocks = 500  # 0.5 s
    t0 = time.perf_counter()
    for _ in range(n_blocks):
        plate.step_block(i, 32)
    rest = n_blocks * 32 * TS / (time.perf_counter() - t0)
    plate.set_hover(2e-3)
    i_h = plate.hover_currents(2e-3)
    t0 = time.perf_counter()
    for _ in range(n_blocks):
        plate.step_block(i_h, 32)
    hover = n_blocks * 32 * TS / (time.perf_counter() - t0)
    print(f"\nplate speed, M=32, fs=32 kHz, substeps=1: {rest:.2f} sim-s/wall-s on the screws, "
          f"{hover:.2f} sim-s/wall-s hovering")
    assert rest > 0.5 and hover > 0.5  # loose: only catches gross regressions


def test_the_plates_current_gain_is_the_one_of_eq_2_table_2_and_fig_3():
    """The input gain of law (20), d y_k'' / d i_k at hover, from the truth by a step of each channel's current
    (i_4 = (i_2 + i_3) / 2 as in (18)), against the hand calculation from (2), Table 2 and Fig. 3: with
    d(h) = lambda^-1/2 h, F = m g / 4 per magnet and the decoupled gain rho = 1/k1 + 1/k2 + 1/m of (15),
    gamma_i = rho * dF/di = rho * 2 sqrt(lambda F) / h. At 2 mm that is 11.4 m/(A s^2), i.e. gamma_i0 = 22.9
    with y in mm; the paper's gamma_i0 = 40 (chosen on its bed from Fig. 8) is 1.75 times this plate's."""
    pm, mm = PlateModel(), MagnetModel()
    F = pm.m * pm.g / 4
    hand = pm.rho * 2 * math.sqrt(mm.lam * F) / 2e-3
    assert hand == pytest.approx(11.43, abs=0.01)
    gains = Plate(TruthParameters(bend_enabled=False, noise_std=0.0, quant=0.0)).current_gains(2e-3)
    assert np.all(np.abs(np.array(gains) / hand - 1) < 0.12), gains  # 10.4, 12.5, 11.8 m/(A s^2)
    assert 40 * 1e-3 / 2e-3 / np.mean(gains) > 1.6  # the paper's gamma_i(2 mm) = 20 against about 11.6
