"""The Jacobian of the linearised loop by compression (maglev_bringup.analysis.linearise.jacobian): the window's
columns from a few steps of F give the same A as every column by itself, and a failed check falls back to
that."""
import numpy as np
import pytest

from maglev_bringup.analysis import linearise as lin
from maglev_bringup.analysis import stability
from maglev_common.state import field_slices, flatten, unflatten


@pytest.fixture(scope="module")
def hover():
    """The paper's law (14) at M = 32 on its hover (maglev.yaml: its model prediction keeps the controller's
    last command live too), the entries that reach the loop, and A column by column."""
    cfg = lin.analysis_config(law="mfc_v", block=32)
    op, kept, _ = lin.linearised(stability.operating_point(cfg))
    return op, kept, lin.scaled(lin.jacobian(op, kept, compress=False), op, kept).toarray()


def test_the_compressed_jacobian_is_the_column_by_column_one(hover):
    """Same entries to 1e-10 of the largest (measured 4e-15 on fig6 points at M = 1), with far fewer steps of F."""
    op, kept, full = hover
    calls = []
    F = lin.step_map(op)
    original = lin.step_map
    lin.step_map = lambda o: (lambda x: (calls.append(1), F(x))[1])
    try:
        A = lin.scaled(lin.jacobian(op, kept), op, kept).toarray()
    finally:
        lin.step_map = original
    assert np.max(np.abs(A - full)) <= 1e-10 * np.max(np.abs(full))
    window = field_slices(op.record)["estimator.window"]
    n_window = np.count_nonzero((kept >= window.start) & (kept < window.stop))
    assert n_window > 1000 and len(calls) < 0.1 * 2 * kept.size


def test_the_sums_sensitivity_from_one_sample_runs_is_that_of_a_block_from_each_entry(hover):
    """The estimates after one block of M samples from a checkpoint with one window entry set (the rest zero)
    against lin.sums_sensitivity's runs of one-sample blocks from the newest row, for entries of every row of
    a y and an input column."""
    op, kept, _ = hover
    record = op.record
    window = field_slices(record)["estimator.window"]
    first = min(f.start for name, f in field_slices(record).items() if name.startswith("estimator."))
    rows, cols = record.estimator.window.shape
    M = op.loop.stages.M
    entries = [window.start + r * cols + c for r in range(0, rows, 7) for c in (0, 3)]
    H = lin.sums_sensitivity(op, entries)
    est = op.loop.stages.estimator
    zero = np.zeros(flatten(record.estimator).size)

    def block(v):
        est.restore(unflatten(record.estimator, v))
        return est.process_block(np.zeros((M, 3)), np.zeros((1, 4, 3)), 0.0).vector()

    base = block(zero)
    for i, e in enumerate(entries):
        v = zero.copy()
        v[e - first] = 1e-3
        np.testing.assert_allclose(H[:, i], (block(v) - base) / 1e-3, rtol=1e-9, atol=1e-9 * np.max(np.abs(H)))
    est.restore(record.estimator)
    assert np.count_nonzero(np.any(H != 0, axis=0)) >= 0.8 * len(entries) * (rows - M) / rows


def test_a_failed_check_takes_every_column_by_itself(hover, monkeypatch):
    op, kept, full = hover
    monkeypatch.setattr(lin, "COMPRESS_CHECK", -1.0)
    A = lin.scaled(lin.jacobian(op, kept), op, kept).toarray()
    np.testing.assert_array_equal(A, full)
