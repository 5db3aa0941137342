"""tempcal's exports are in the board frame the flight stacks' temperature corrections work in
(docs/temperature-calibration.md, "Frames"; session 6 T6-8): ArduPilot logs its IMU samples
after INS_TCAL, the offsets, INS_ACCSCAL and AHRS_ORIENTATION, so a fit of the logged samples
is turned back before it is exported. A synthetic DataFlash warm-up with a known bias(T) in
the board frame, logged as ArduPilot would log it, must export that truth."""

import numpy as np
import pytest
from conftest import assert_one_line_error, run_here
from test_logs import _df_file
from test_tempcal import _parm, _qgc

from imucal.algo.rotations import ardupilot_rotation

FMTS = {"IMU": (205, "QBffffffIIfBBHH",
                "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
        "PARM": (206, "QNf", "TimeUS,Name,Value")}
# the board-frame truth (FRD): bias = b0 + k·(T − 30) + q·(T − 30)², per axis
K_G = np.array([2e-4, -3e-4, 1e-4])      # rad/s/°C
Q_G = np.array([4e-6, 0.0, -2e-6])       # rad/s/°C²
K_A = np.array([3e-3, -2e-3, 4e-3])      # m/s²/°C
Q_A = np.array([0.0, 5e-5, 0.0])
OFFS = np.array([0.2, -0.1, 0.3])        # INS_ACCOFFS, m/s²
GYROFFS = np.array([0.01, -0.02, 0.005])
SCALE = np.array([1.02, 0.98, 1.01])     # INS_ACCSCAL


def warm_log(path, orientation: int, params: dict | None = None, scale=SCALE, seed=0,
             instance: int = 0):
    """20 minutes at 50 Hz from 15 to 45 °C, the board still (upside down for ROLL_180: the
    vehicle level), logged as ArduPilot does: v = R·S·(v_board − offset)."""
    rng = np.random.default_rng(seed)
    n = 60_000
    temp = np.linspace(15.0, 45.0, n)
    x = (temp - 30.0)[:, None]
    r = ardupilot_rotation(orientation)
    gravity_body = np.array([0.0, 0.0, -9.80665])  # level: the accelerometer reads −g on z
    a_board = r.T @ gravity_body + 0.1 + K_A * x + Q_A * x ** 2
    g_board = np.array([0.02, -0.01, 0.03]) + K_G * x + Q_G * x ** 2
    a_log = ((a_board - OFFS) * scale) @ r.T + rng.normal(0, 2e-3, (n, 3))
    g_log = (g_board - GYROFFS) @ r.T + rng.normal(0, 2e-4, (n, 3))
    tag = "" if instance == 0 else str(instance + 1)  # INS_ACCSCAL, INS_ACC2SCAL, …
    params = {"AHRS_ORIENTATION": orientation, **{f"INS_ACC{tag}SCAL_{a}": s for a, s in
                                                   zip("XYZ", scale, strict=True)},
              **(params or {})}
    recs = [("PARM", (1000, k.encode(), float(v))) for k, v in params.items()]
    for i in range(n):
        recs.append(("IMU", (2_000_000 + i * 20_000, instance, *g_log[i], *a_log[i], 0, 0,
                             temp[i], 1, 1, 50, 50)))
    _df_file(path, FMTS, recs)


def truth_coefficients(k, q):
    """ArduPilot's INS_TCAL c1..c3 (×1e6, about 35 °C) of k·(T − 30) + q·(T − 30)² (FRD)."""
    return np.stack([(k + 10 * q) * 1e6, q * 1e6, 0 * k])  # 3 powers × 3 axes


def exported(p, tag):
    return np.array([[p[f"INS_TCAL1_{tag}{k}_{ax}"] for ax in "XYZ"] for k in (1, 2, 3)])


@pytest.mark.parametrize("orientation", [8, 2, 0])
def test_ardupilot_export_is_the_board_frame_truth(tmp_path, orientation):
    log = tmp_path / f"warm{orientation}.bin"
    warm_log(log, orientation)
    proc = run_here("tempcal", log, "--order", "2", "--ardupilot", tmp_path / "a.parm",
                    "--px4", tmp_path / "p.params")
    p = _parm(tmp_path / "a.parm")
    g, a = exported(p, "GYR"), exported(p, "ACC")
    tg, ta = truth_coefficients(K_G, Q_G), truth_coefficients(K_A, Q_A)
    # slopes: gyro to 1 % of the largest, accelerometer to 1 %
    assert np.abs(g - tg).max() < 0.01 * np.abs(tg).max(), (g, tg)
    assert np.abs(a - ta).max() < 0.01 * np.abs(ta).max(), (a, ta)
    q = _qgc(tmp_path / "p.params")
    x1 = np.array([q[f"TC_G0_X1_{i}"] for i in range(3)])
    tref = q["TC_G0_TREF"]
    assert np.abs(x1 - (K_G + 2 * Q_G * (tref - 30))).max() < 0.01 * np.abs(K_G).max()
    if orientation:
        assert "AHRS_ORIENTATION" in proc.stderr and "board frame" in proc.stderr


def test_shipped_log_export_unchanged_with_orientation_zero(tmp_path):
    """A log with AHRS_ORIENTATION 0 and unit scales: the export is the fit's (FRD) itself."""
    from imucal.analysis.tempcal import tempcal
    from imucal.io.load import load_imu

    log = tmp_path / "w0.bin"
    warm_log(log, 0, scale=np.ones(3))
    r = tempcal(load_imu(log))
    assert r.export_frame is None and r.export_refusal is None
    assert r.export_correction() == r.correction


def test_ins_tcal_enabled_during_the_log_warns(tmp_path):
    log = tmp_path / "tc.bin"
    warm_log(log, 0, {"INS_TCAL1_ENABLE": 1})
    proc = run_here("tempcal", log, "--order", "2", "--ardupilot", tmp_path / "a.parm")
    assert "INS_TCAL1_ENABLE was 1" in proc.stderr and "residual" in proc.stderr


def test_custom_orientation_refuses_the_export(tmp_path):
    log = tmp_path / "cu.bin"
    warm_log(log, 0, {"AHRS_ORIENTATION": 101})
    out = tmp_path / "cal.json"
    assert_one_line_error(run_here("tempcal", log, "--ardupilot", tmp_path / "a.parm",
                                   check=False), "AHRS_ORIENTATION 101", "ROTATION_CUSTOM_1",
                          "drop --ardupilot")
    assert not (tmp_path / "a.parm").exists()
    run_here("tempcal", log, "-o", out)  # the calibration file (the log's frame) is written
    assert out.exists()


def _px4(topic: str, **params):
    from types import SimpleNamespace

    return SimpleNamespace(shown="px4.ulg", log_info={
        "format": "PX4 ULog", "source": {"topic": topic, "instance": 0},
        "metadata": {f"param.{k}": str(v) for k, v in params.items()}})


def test_px4_sensor_combined_after_the_board_rotation():
    """PX4's sensor_combined is after SENS_BOARD_ROT and the thermal compensation; its
    sensor_accel / sensor_gyro are the board frame before them (where TC_* apply)."""
    from imucal.analysis.tempcal import board_frame

    frame, refusal, warns = board_frame(_px4("sensor_combined", SENS_BOARD_ROT=4))
    assert frame is None and "SENS_BOARD_ROT 4" in refusal and "--topic sensor_accel" in refusal
    frame, refusal, warns = board_frame(_px4("sensor_combined", SENS_BOARD_ROT=0,
                                             TC_A_ENABLE=1, TC_G_ENABLE=0))
    assert frame is None and refusal is None and len(warns) == 1
    assert "TC_A_ENABLE 1" in warns[0] and "residual" in warns[0]
    for topic in ("sensor_accel", "sensor_accel_fifo"):
        assert board_frame(_px4(topic, SENS_BOARD_ROT=4, TC_A_ENABLE=1)) == (None, None, [])


def test_an_imported_session_exports_the_board_frame_too(tmp_path):
    """`imucal import` keeps the log's parameters: tempcal of the session turns the export
    back as tempcal of the log does (ROLL_180 here)."""
    log = tmp_path / "w8.bin"
    warm_log(log, 8)
    session = tmp_path / "w8.mcap"
    run_here("import", log, "-o", session)
    run_here("tempcal", session, "--order", "2", "--ardupilot", tmp_path / "s.parm")
    run_here("tempcal", log, "--order", "2", "--ardupilot", tmp_path / "l.parm")
    s, lg = _parm(tmp_path / "s.parm"), _parm(tmp_path / "l.parm")
    for tag, truth in (("GYR", truth_coefficients(K_G, Q_G)), ("ACC", truth_coefficients(K_A, Q_A))):
        assert np.abs(exported(s, tag) - truth).max() < 0.01 * np.abs(truth).max()
        assert np.abs(exported(s, tag) - exported(lg, tag)).max() < 0.005 * np.abs(truth).max()


def test_second_imu_uses_its_own_parameters_and_names_its_number(tmp_path):
    """IMU instance 1 (ArduPilot's IMU 2): INS_ACC2SCAL and INS_TCAL2_ENABLE are its; exporting
    it as INS_TCAL1 is warned about."""
    log = tmp_path / "imu2.bin"
    warm_log(log, 2, {"INS_TCAL2_ENABLE": 1, "INS_TCAL1_ENABLE": 0}, instance=1)
    proc = run_here("tempcal", log, "--order", "2", "--ardupilot", tmp_path / "a.parm")
    assert "--ardupilot-imu 2" in proc.stderr and "INS_TCAL2_ENABLE was 1" in proc.stderr
    run_here("tempcal", log, "--order", "2", "--ardupilot", tmp_path / "b.parm",
             "--ardupilot-imu", "2")
    p = _parm(tmp_path / "b.parm")
    ta = truth_coefficients(K_A, Q_A)
    got = np.array([[p[f"INS_TCAL2_ACC{k}_{ax}"] for ax in "XYZ"] for k in (1, 2, 3)])
    assert np.abs(got - ta).max() < 0.01 * np.abs(ta).max()


def test_sensor_rate_batch_samples_are_the_board_frame():
    """INS_LOG_BAT_OPT bit 0: the batch sampler samples at sensor rate, before INS_TCAL, the
    offsets and AHRS_ORIENTATION; otherwise it logs the corrected (body-frame) samples."""
    from types import SimpleNamespace

    from imucal.analysis.tempcal import board_frame

    def log(opt):
        return SimpleNamespace(shown="b.bin", log_info={
            "format": "ArduPilot DataFlash", "source": {"topic": "ISBH", "instance": 0},
            "metadata": {"param.AHRS_ORIENTATION": "8", "param.INS_LOG_BAT_OPT": str(opt),
                         "ins_tcal_active": "1"}})

    assert board_frame(log(1)) == (None, None, [])
    frame, refusal, warns = board_frame(log(2))
    assert frame is not None and refusal is None and any("INS_TCAL1" in w for w in warns)
    assert np.allclose(frame[1], np.diag([1.0, -1.0, -1.0]) @ ardupilot_rotation(8).T
                       @ np.diag([1.0, -1.0, -1.0]))
