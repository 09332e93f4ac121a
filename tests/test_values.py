"""The one clean-up of values for JSON, CSV and the database: NaN and both infinities are
"no value", numpy scalars become Python's, everything else passes unchanged."""

import json
import math

import numpy as np

from lumenforce.service.storage.recorder import _cell
from lumenforce.values import finite_or_none, plain


def test_non_finite_floats_of_every_kind_become_none():
    for bad in (math.nan, math.inf, -math.inf, np.float32("nan"), np.float64("-inf")):
        assert plain(bad) is None
        assert finite_or_none(bad) is None
        assert _cell(bad) is None  # the recorder once let inf through to the database


def test_numbers_and_other_values_pass_as_plain_python():
    assert plain(np.float32(0.5)) == 0.5 and type(plain(np.float32(0.5))) is float
    assert plain(np.int64(3)) == 3 and type(plain(np.int64(3))) is int
    assert plain("ok") == "ok" and plain(None) is None and plain(True) is True
    assert finite_or_none(np.int64(2)) == 2.0 and finite_or_none(None) is None
    assert json.dumps([plain(v) for v in (np.float64(1.25), math.inf)],
                      allow_nan=False) == "[1.25, null]"
