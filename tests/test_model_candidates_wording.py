"""calibrate's model candidates tell missing poses from a model that does not fit (session 9
T9-20): on a simulated hand-held capture (seed 9, a board with 1–3 % scale errors) the bias-only
model was "not identifiable … not determined: bias_x, bias_y" although the bias + scale model of
the same poses determines them; its biases are determined but loose — the model leaves the
scale errors as residual, which its BIC says."""

from __future__ import annotations

import json

import numpy as np
from conftest import make_session, run_here

from imucal.io.load import load_imu


def test_a_model_that_does_not_fit_is_not_called_undetermined(sim_dir):
    path = make_session(sim_dir, "handheld9", scenario="hand-held", seed=9)
    out = json.loads(run_here("calibrate", path, "--json").stdout)
    acc = out["accel"]
    cands = acc["model_candidates"]
    assert acc["model"] == 6 and cands["6"]["identifiable"]
    three = cands["3"]
    assert three["not_determined"] == [] and set(three["loose"]) >= {"bias_x"}, three
    assert "not determined" not in three["why"] and "does not fit the poses" in three["why"]
    assert "3: does not fit (BIC +" in acc["model_reason"]
    assert "3: not identifiable" not in acc["model_reason"]
    # what it misses is the board's scale error (truth: beyond 1 % on some axis)
    t = np.array(load_imu(path).truth_params["accel_T"])
    assert np.abs(np.diag(t) - 1).max() > 0.01
    assert three["bic"] - cands["6"]["bic"] > 100
