"""flightctl.records.rows_array: the values and shape of np.asarray over per-tick rows."""

import numpy as np
import pytest

from flightctl.records import rows_array


def test_rows_array_equals_asarray_bit_for_bit():
    rng = np.random.default_rng(7)
    rows = [tuple(float(v) for v in rng.standard_normal(3)) for _ in range(500)]
    rows[3] = (1, -0.0, float("nan"))            # an int, a negative zero and a NaN keep their bits
    got, want = rows_array(rows, 3), np.asarray(rows, dtype=float)
    assert got.shape == want.shape == (500, 3) and got.dtype == want.dtype
    assert got.tobytes() == want.tobytes()


def test_rows_array_of_no_rows_has_the_width():
    assert rows_array([], 4).shape == (0, 4)


def test_rows_array_refuses_a_short_row():
    with pytest.raises(ValueError):
        rows_array([(1.0, 2.0, 3.0), (1.0, 2.0)], 3)
