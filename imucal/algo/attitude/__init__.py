"""Attitude estimators: one module per method (numpy/numba in, quaternions out).

Conventions (docs/conventions.md §2): quaternions (w, x, y, z), scalar first, sensor → world (ENU, z up);
gyro in rad/s and accelerometer in m/s², sensor frame; times in s.
"""
