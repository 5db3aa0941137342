"""The white-noise density's 68 % interval holds the simulated truth about 68 % of the time
(finding T9-15): on 5-minute still sessions at 100 Hz behind the DLPF the fit takes the
band-limit deficit on some axes and not on others, N moving by ~1 % with it; an interval
computed as if the left-out deficit were known to be absent held the truth on 39 % of the
axes (half-width 0.76 % against a scatter of 1.2 %)."""

import numpy as np
from conftest import make_session

from imucal.analysis.drift import drift
from imucal.io.load import load_imu

SEEDS = range(41, 53)


def test_white_noise_interval_covers_the_simulated_truth(sim_dir):
    hits = {"accel": [], "gyro": []}
    ratios = {"accel": [], "gyro": []}
    widths = {"accel": [], "gyro": []}
    for seed in SEEDS:
        path = make_session(sim_dir, f"white_cov_{seed}", scenario="static", seed=seed,
                            duration_s=300.0)
        data = load_imu(path)
        truth = data.truth_params["noise_effective"]
        r = drift(data)
        for name in hits:
            n_true = truth[f"{name}_noise_density"]
            for fit in r.sensors[name].fits:
                w = fit.terms["white"]
                assert w.value is not None and w.ci is not None
                ratios[name].append(w.value / n_true)
                widths[name].append((w.ci[1] - w.ci[0]) / 2 / w.value)
                hits[name].append(w.ci[0] <= n_true <= w.ci[1])
    # 72 axes (12 sessions × 3 axes × 2 sensors): a true 68 % gives 0.57…0.79 nineteen times
    # in twenty; before the fix 0.40 (accel 0.50, gyro 0.31), after 0.62 (0.56, 0.69)
    cover = float(np.mean(hits["accel"] + hits["gyro"]))
    assert 0.52 <= cover <= 0.85, cover
    for name in hits:
        assert abs(float(np.mean(ratios[name])) - 1.0) < 0.01, (name, np.mean(ratios[name]))
        # and not by an interval too wide to say anything: the values scatter by 1.2–1.4 %
        assert float(np.mean(widths[name])) < 0.02, (name, np.mean(widths[name]))
