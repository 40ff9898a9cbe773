"""A law is one unit: the table of laws (maglev_control.laws.LAW_SPECS) gives LAWS, each law's input choice,
the gains, the kernels' table, the controller node's parameters and the figures' labels; a toy law added to the
table in a few lines goes through all of them, and through the kernel, with no other change."""
from dataclasses import fields

import numpy as np
import pytest

from maglev_bringup.results import figures, tables
from maglev_control import allocation, estimation, layout, laws
from maglev_control.estimation import Estimates
from maglev_control.laws import LAW_SPECS, ControllerStage, GainSpec, Gains, LawSpec, input_of, law_table
from maglev_control.nodes import controller_node

#: The toy law: law (14) on v again, with a gain of its own. Its specification is all it needs.
TOY = LawSpec("mfc_toy", "(14')", "v", GainSpec("gamma_toy", 0.5, "dimensionless", "Input gain of the toy law",
                                                0.01, 10.0), 1.0, "mfc", "toy (14')", {"color": "black"})
SPECS = LAW_SPECS + (TOY,)


def _estimates(rng) -> Estimates:
    """Estimates of plausible size at 2 mm, from one vector in the layout of layout.EST_FIELDS."""
    v = rng.normal(size=layout.EST_SIZE) * 1e-2
    v[layout.MFC_Y:layout.MFC_Y + 3] = v[layout.MBC_Y:layout.MBC_Y + 3] = 2e-3 + 1e-5 * rng.normal(size=3)
    part = {name: v[layout.EST_OFFSET[name]:layout.EST_OFFSET[name] + n] for name, n in layout.EST_FIELDS}
    return Estimates(t=0.0, y=part["mfc_y"].copy(), **{k: p.copy() for k, p in part.items() if k != "g_s"},
                     g_s=part["g_s"].reshape(layout.N_KINDS, 3).copy())


def test_the_table_gives_the_laws_their_inputs_gains_parameters_and_labels():
    table = law_table()
    assert laws.LAWS == table.names == tuple(s.name for s in LAW_SPECS)
    assert laws.LAW_CODES == laws.LAWS + (laws.LAND,) and laws.LAND_CODE == len(laws.LAWS)
    assert laws.LAW_INPUT == {s.name: s.kind for s in LAW_SPECS}
    assert allocation.INPUT_KINDS is layout.INPUT_KINDS and estimation.EST_FIELDS is layout.EST_FIELDS
    assert tuple(f.name for f in fields(Gains)) == laws.GAIN_FIELDS == controller_node.GAINS
    g = Gains(gamma_u=1.4e-5)
    np.testing.assert_array_equal(ControllerStage(g).gain_vector, [getattr(g, n) for n in laws.GAIN_FIELDS])
    params = {p.name: p for p in controller_node.PARAMS}
    assert params["law"].choices == params["fallback"].choices == laws.LAWS
    for spec in table.gains:
        assert (params[spec.name].default, params[spec.name].range) == (spec.default, (spec.low, spec.high))
        assert spec.unit in params[spec.name].description
    assert figures.LAW_LABELS == {s.name: s.label for s in LAW_SPECS}
    assert figures.LAW_STYLE == {s.name: s.style for s in LAW_SPECS}
    assert laws.Gains().input_gain("i") == -laws.Gains().gamma_i0


def test_a_toy_law_is_one_specification():
    table = law_table(SPECS)
    toy = table.names.index("mfc_toy")
    assert toy == len(LAW_SPECS) and table.gains[table.gain[toy]] == TOY.gain
    assert [table.gains[i].name for i in table.own[toy]] == ["kp_mfc_toy", "kd_mfc_toy"]
    # the controller node: a choice of `law` and `fallback`, and its gain as a parameter with unit and range
    params = {p.name: p for p in controller_node.law_params(SPECS)}
    assert params["law"].check("mfc_toy") is None and "mfc_toy (14')" in params["law"].description
    assert "must be one of" in params["law"].check("mfc_nope")
    assert params["gamma_toy"].range == (0.01, 10.0) and params["gamma_toy"].default == 0.5
    assert params["gamma_toy"].descriptor().floating_point_range[0].to_value == 10.0
    # the kernel: its row of the table gives law (14) with gamma_v = 0.5, to the bit
    rng = np.random.default_rng(25)
    est, ref = _estimates(rng), np.array([[2e-3] * 3, [1e-3] * 3, [0.1] * 3])
    gains = np.array([(g.default if g.name == "gamma_toy" else getattr(Gains(), g.name, g.default))
                      for g in table.gains])
    values, y_hat, f_hat = np.empty(3), np.empty(3), np.empty(3)
    b0 = table.sign[toy] * gains[table.gain[toy]]
    input_of(table.observer[toy], table.kind[toy], b0, est.vector(), est.y, ref, gains[0], gains[1], 9.81,
             values, y_hat, f_hat, 0.0, np.array([-1.0, 0.0, 0.0, 0.0]))
    kind, v14, y14, f14 = ControllerStage(Gains(gamma_v=0.5)).evaluate("mfc_v", est, ref)
    assert layout.INPUT_KINDS[table.kind[toy]] == kind == "v"
    np.testing.assert_array_equal(values, v14)
    np.testing.assert_array_equal(y_hat, y14)
    np.testing.assert_array_equal(f_hat, f14)
    # the figures: its label and style
    assert figures.law_labels(SPECS)["mfc_toy"] == "toy (14')"
    assert figures.law_styles(SPECS)["mfc_toy"] == {"color": "black"}


def test_table_3_shows_a_dash_for_a_law_the_paper_does_not_have(monkeypatch):
    cell = {"rms_um": [1.0, 2.0, 3.0], "stable": True}
    assert "-)" not in tables.format_table3({"vertical": {law: cell for law in laws.LAWS}})
    monkeypatch.setattr(tables, "LAWS", laws.LAWS + ("mfc_toy",))  # the columns follow LAWS
    lines = tables.format_table3({"vertical": {law: cell for law in laws.LAWS + ("mfc_toy",)}}).splitlines()
    assert lines[1].endswith("mfc_toy") and lines[3].endswith("1.0 (    -)")


@pytest.mark.parametrize("bad, why", [
    (LAW_SPECS[1]._replace(name="mbc"), "taken"),
    (TOY._replace(kind="x"), "kind 'x'"),
    (TOY._replace(sign=0.5), "sign 0.5"),
    (TOY._replace(gain=None), "needs its input gain"),
    (TOY._replace(gain=TOY.gain._replace(name="gamma_v")), "differs"),
])
def test_a_bad_specification_is_refused_with_a_reason(bad, why):
    with pytest.raises(ValueError, match=why):
        law_table(LAW_SPECS + (bad,))
