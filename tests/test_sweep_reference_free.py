"""The reference-free sweep score (no ground truth): its warnings and how its choice tracks
truth's (finding T12-13)."""
import json

from conftest import make_session, run_here

from imucal.analysis.fuse import fuse, inclination_rmse_deg, sweep
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.load import load_imu


def test_reference_free_best_at_the_low_edge_says_no_optimum(tmp_path, sim_dir):
    """Seed 9's flight as a CSV (no truth): the reference-free score falls
    towards K = 0, so on the grid 0.05…0.7 its best is the first, lowest gain; the warning says
    the score found no optimum (not "widen the grid"), and truth's own optimum on the same
    recording lies far above the grid (K ≈ 0.99), which is why widening would mislead."""
    session = make_session(sim_dir, "sf9", scenario="flight", seed=9)
    csv = tmp_path / "sf9.csv"
    run_here("export", session, "-o", csv)
    r = run_here("sweep", csv, "--gains", "0.05:0.7:0.05", "--json")
    obj = json.loads(r.stdout)
    assert obj["score"] == "reference_free_deg"
    assert obj["best_gain"] == min(obj["gains"]) == 0.05
    text = " ".join(obj["warnings"])
    assert "reference-free score found no optimum inside the grid" in text
    assert "widen the grid" not in text and "--reference" in text
    d = load_imu(session)
    truth = sweep(d, "complementary", None, d.truth_q)
    assert truth.best > 0.98  # the true optimum: far beyond the grid's other end
    # the default grid too: the lowest gain (T 0.01 s), said the same way; the truth RMSE there
    # is 1.169 × the truth-best (README "sweep", reference_free_score's docstring: seed 9)
    free = sweep(load_imu(csv), "complementary", None, None)
    assert abs(free.best_time_constant_s - 0.01) < 1e-9
    assert any("found no optimum inside the grid" in w for w in free.warnings)
    at = inclination_rmse_deg(fuse(d, fuse_settings("complementary", gain=free.best)).q,
                              d.truth_q)
    assert 1.15 < at / truth.best_score < 1.19
