"""The paper's model claims: (1), (4), (11), (12), (18) and the allocation limits."""
import numpy as np
import pytest

from maglev_control.allocation import INPUT_KINDS, Allocator, AllocatorConfig
from maglev_control.laws import LAWS
from maglev_common.model import MagnetModel, PlateModel
from maglev_control.sensor import plane_maps

plate = PlateModel()


def test_pseudo_inverse_decouples():
    """P^-1 B V = I: the pseudo-inverse allocation (11) realises any v exactly."""
    np.testing.assert_allclose(plate.input_matrix @ plate.V, np.eye(3), atol=1e-12)


def test_V_matches_printed_eq_11():
    m, k1, k2 = plate.m, plate.k1, plate.k2
    printed = 0.25 * np.array([[(-k1 - k2) / 2, (-m + k1) / 2, (-m + k2) / 2],
                               [(k1 - k2) / 2, (-m - k1) / 2, (-m + k2) / 2],
                               [(-k1 + k2) / 2, (-m + k1) / 2, (-m - k2) / 2],
                               [(k1 + k2) / 2, (-m - k1) / 2, (-m - k2) / 2]])
    np.testing.assert_allclose(plate.V, printed, rtol=1e-12)


def test_rho_is_the_diagonal_of_P_inv_B_and_about_0_84():
    """Eq. (15): rho = 1/k1 + 1/k2 + 1/m; Sec. 4.1 quotes gamma_F = 0.84 1/kg."""
    np.testing.assert_allclose(np.diag(plate.input_matrix[:, :3]), -plate.rho)
    assert plate.rho == pytest.approx(0.84, abs=0.005)


def test_gap_map_is_the_plane_through_three_sensors():
    """Eq. (4) equals the plane (3) evaluated at the magnets."""
    _, H = plane_maps(plate, (1, 2, 3))
    np.testing.assert_allclose(H, plate.K, atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(5):
        z, p, q = rng.uniform(1e-3, 5e-3), rng.uniform(-5e-3, 5e-3), rng.uniform(-5e-3, 5e-3)
        s = lambda xy: z + p * xy[:, 0] + q * xy[:, 1]
        y = s(plate.sensor_positions)
        np.testing.assert_allclose(plate.K @ y[:3], s(plate.magnet_positions), atol=1e-15)
        for sel in [(2, 3, 4), (1, 3, 4), (1, 2, 4)]:  # Remark 2
            Y, H = plane_maps(plate, sel)
            ys = y[[i - 1 for i in sel]]
            np.testing.assert_allclose(H @ ys, s(plate.magnet_positions), atol=1e-15)
            np.testing.assert_allclose(Y @ ys, y[:3], atol=1e-15)


def test_plane_maps_reject_bad_selection():
    with pytest.raises(ValueError, match="three different sensors"):
        plane_maps(plate, (1, 1, 2))


def test_force_law_and_its_inverse():
    mm = MagnetModel()
    h = np.array([2e-3, 2.5e-3, 1.5e-3, 3e-3])
    F = np.array([10.0, 12.0, 8.0, 0.0])
    np.testing.assert_allclose(mm.force(mm.current(F, h), h), F, atol=1e-12)  # (2) and (12)
    np.testing.assert_allclose(mm.d(h), np.asarray(mm.d0) + np.asarray(mm.d1) * h)


def test_hover_allocation_of_v_carries_the_weight():
    """v = -g (1,1,1) in (5) hovers: the four forces sum to m g, evenly."""
    alloc = Allocator()
    h = np.full(4, 2e-3)
    out = alloc.step("v", np.full(3, -plate.g), h)
    F = alloc.model.magnets.force(out.currents, h)
    assert F.sum() == pytest.approx(plate.m * plate.g, rel=1e-12)
    np.testing.assert_allclose(F, plate.m * plate.g / 4, rtol=1e-12)
    assert not out.saturated.any()
    np.testing.assert_allclose(out.applied[0], -plate.g, rtol=1e-12)  # the applied v is the commanded v


def test_F4_rule_18_and_u_and_i_inputs():
    alloc = Allocator()
    h = np.array([2e-3, 2.2e-3, 1.8e-3, 2e-3])
    out = alloc.step("F", [10.0, 12.0, 14.0], h)
    F = alloc.model.magnets.force(out.currents, out.h)
    np.testing.assert_allclose(F, [10, 12, 14, 13], rtol=1e-12)  # a = (0, 1/2, 1/2)
    u = np.array([4e6, 5e6, 6e6])
    out = alloc.step("u", u, h)
    np.testing.assert_allclose(out.currents, np.sqrt(np.append(u, 5.5e6)) * h, rtol=1e-12)  # i = sqrt(u) h
    np.testing.assert_allclose(out.applied[INPUT_KINDS.index("u")], u, rtol=1e-12)
    out = alloc.step("i", [1.0, 2.0, 3.0], h)
    np.testing.assert_allclose(out.currents, [1, 2, 3, 2.5])


def test_limits_are_applied_and_reported():
    alloc = Allocator(config=AllocatorConfig())
    out = alloc.step("i", [9.0, -1.0, 1.0], [0.1e-3, 7e-3, 2e-3, 2e-3])
    np.testing.assert_allclose(out.currents[:3], [8.0, 0.0, 1.0])
    assert list(out.saturated[:3]) == [True, True, False]
    np.testing.assert_allclose(out.h[:2], [0.8e-3, 5.5e-3])  # gaps clamped to 0.8-5.5 mm
    out = alloc.step("v", [np.nan, 0.0, 0.0], np.full(4, 2e-3))
    assert np.all(np.isfinite(out.currents)) and out.saturated.any()  # NaN never reaches a current


def test_allocator_config_validation():
    with pytest.raises(ValueError, match="sum"):
        AllocatorConfig(a=(0.5, 0.5, 0.5))
    for bad, match in (({"i_max": 0.0}, "i_max"), ({"h_min": 5.5e-3}, "h_min"), ({"h_min": 0.0}, "h_min")):
        with pytest.raises(ValueError, match=match):
            AllocatorConfig(**bad)


def test_weighted_allocation_realises_v_with_the_least_weighted_force():
    """(11) with a weight per magnet: P^-1 B V = I still; of all F with B F = P v it is the one with the least
    sum of F_j^2 / w_j (no part along B's null space (1, -1, -1, 1) in the W^-1 metric); all weights equal is
    the paper's B^+ P, bit for bit. The allocator shares the hover as B^+ P does (a quarter of the plate's
    weight each, whatever the weights) and the deviation from it by the weighted V, so a smaller w_4 gives
    magnet 4 a smaller share of every correction."""
    w = np.array([1.0, 1.0, 1.0, 0.5])
    V = plate.weighted_V(w)
    np.testing.assert_allclose(plate.input_matrix @ V, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.array([1.0, -1.0, -1.0, 1.0]) @ (V / w[:, None]), 0.0, atol=1e-12)
    assert np.array_equal(plate.weighted_V((2.0, 2.0, 2.0, 2.0)), plate.V)
    h, v0, dv = np.full(4, 2e-3), np.full(3, -plate.g), np.array([0.5, 0.3, -0.2])
    alloc = Allocator(config=AllocatorConfig(w_mbc=tuple(w)))
    force = alloc.model.magnets.force
    F0 = force(alloc.step("v", v0, h, LAWS.index("mbc")).currents, h)
    assert F0.sum() == pytest.approx(plate.m * plate.g, rel=1e-12)
    np.testing.assert_allclose(F0 / F0.sum(), 0.25, rtol=1e-12)
    dF = force(alloc.step("v", v0 + dv, h, LAWS.index("mbc")).currents, h) - F0
    np.testing.assert_allclose(dF, V @ dv, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(plate.input_matrix @ dF, dv, atol=1e-9)
    for bad in ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 0.0), (1.0, -1.0, 1.0, 1.0), (1.0, 1.0, 1.0, np.nan)):
        with pytest.raises(ValueError, match="w_mfc_v must be 4 positive"):
            AllocatorConfig(w_mfc_v=bad)


def test_each_law_that_commands_v_gets_its_own_weights():
    """The command names its law: the MBC's weights apply to the MBC's v only; MFC-v, a landing (-1) or a law of
    another input keep B^+ P; at the hover all laws command the same currents, so a switch between them is
    bumpless."""
    alloc = Allocator(config=AllocatorConfig(w_mbc=(1.0, 1.0, 1.0, 0.5)))
    h, v0 = np.full(4, 2e-3), np.full(3, -plate.g)
    v = v0 + np.array([0.5, 0.5, 0.5])
    weighted = alloc.step("v", v, h, LAWS.index("mbc")).currents
    for law in (LAWS.index("mfc_v"), -1, len(LAWS)):
        np.testing.assert_array_equal(alloc.step("v", v, h, law).currents, Allocator().step("v", v, h).currents)
    np.testing.assert_allclose(alloc.step("v", v0, h, LAWS.index("mbc")).currents,
                               Allocator().step("v", v0, h).currents, rtol=1e-12)
    hover, paper = (Allocator().step("v", x, h).currents for x in (v0, v))
    assert abs(weighted[3] - hover[3]) < abs(paper[3] - hover[3])  # magnet 4 takes less of the correction
    np.testing.assert_array_equal(alloc.V_law[LAWS.index("mbc")][:, :3], plate.weighted_V((1.0, 1.0, 1.0, 0.5)))
    np.testing.assert_array_equal(alloc.V_law[LAWS.index("mfc_v")], np.column_stack([plate.V, np.zeros(4)]))
