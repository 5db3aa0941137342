"""Analysis file formats: the contract CSV, the attitude CSV, the calibration file, Kalibr's
imu.yaml, and loading any supported input into ImuData (SI units, sensor frame)."""
