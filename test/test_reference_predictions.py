"""The core's predictions are pinned: optimizations must not change them."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
from make_reference_predictions import OUT, predictions  # noqa: E402


@pytest.mark.parametrize("method", ["library", "baseline"])
def test_predictions_equal_the_pinned_reference(method, each_kernel):
    with np.load(OUT, allow_pickle=False) as reference:
        expected = {key: reference[key] for key in reference.files if key.startswith(method + "/")}
    actual = predictions(method)
    assert actual.keys() == expected.keys()
    for key, value in expected.items():
        np.testing.assert_allclose(actual[key], value, rtol=1e-9, atol=1e-12, err_msg=key)
