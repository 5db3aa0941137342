"""`--format text`: seven values in the MPU-6050's register order, ax ay az temp gx gy gz (what a
sketch dumping registers 0x3B–0x48 prints), are read in that order, with a note (finding T9-21:
they were read as ax ay az gx gy gz temp, TEMP_OUT's −3400 counts becoming a −26 deg/s gx and
every gyro axis shifted by one). The documented order is kept wherever the two cannot be told."""

import numpy as np
import pytest
from fakes import TextPort

from imucal import mpu6050
from imucal.device.sources import REGISTER_ORDER_NOTE, SerialTextSource


def _capture(lines: list[str]):
    src = SerialTextSource(TextPort("".join(lines).encode()), 115200, 2, 250, 100.0)
    chunks = []
    while src.ser.in_waiting:
        ch = src.read(0.0)
        if ch is not None and (len(ch.raw) or ch.events):
            chunks.append(ch)
    tail = src.flush()
    if tail is not None:
        chunks.append(tail)
    raw = np.concatenate([c.raw for c in chunks if len(c.raw)])
    events = [e for c in chunks for e in c.events]
    return raw.astype(np.int64), events


def _board(n: int, gyro_noise_counts: float, seed: int = 1) -> np.ndarray:
    """Raw counts in the chip's order (ax ay az temp gx gy gz) of a still board at 26.5 °C:
    accelerometer noise, TEMP_OUT steady within a count, the gyro a bias plus its noise."""
    rng = np.random.default_rng(seed)
    raw = np.empty((n, 7), np.int64)
    raw[:, 0:3] = np.rint([-1234, 567, 16000] + 30 * rng.standard_normal((n, 3)))
    raw[:, 3] = -3400 + rng.integers(-1, 2, n)
    raw[:, 4:7] = np.rint([-300, 12, 45] + gyro_noise_counts * rng.standard_normal((n, 3)))
    return raw


def _lines(raw: np.ndarray, order: str, seq: bool = False) -> list[str]:
    cols = raw if order == "register" else raw[:, [0, 1, 2, 4, 5, 6, 3]]
    return [(f"{i} " if seq else "") + " ".join(str(int(v)) for v in r) + "\r\n"
            for i, r in enumerate(cols)]


@pytest.mark.parametrize("seq", [False, True])
def test_register_order_is_read_as_such(seq):
    sent = _board(400, gyro_noise_counts=4.0)  # ±250 deg/s: 0.03 deg/s rms is 4 counts
    raw, events = _capture(_lines(sent, "register", seq))
    assert len(raw) == len(sent)
    np.testing.assert_array_equal(raw, sent)  # gx −300, temp −3400 where the chip has them
    assert abs(float(mpu6050.temperature_c(raw[:, 3].mean())) - 26.53) < 0.01
    assert events.count(REGISTER_ORDER_NOTE) == 1


@pytest.mark.parametrize("noise", [4.0, 0.5])
def test_documented_order_stays(noise):
    """ax ay az gx gy gz temp, also where the gyro is as steady as a temperature (±2000 deg/s,
    0.5 counts): there the two orders cannot be told and the documented one stands."""
    sent = _board(400, gyro_noise_counts=noise)
    raw, events = _capture(_lines(sent, "documented"))
    np.testing.assert_array_equal(raw, sent)
    assert REGISTER_ORDER_NOTE not in events


def test_a_short_capture_of_seven_values_keeps_every_line():
    """Fewer lines than the order is judged on (50): decided at the end on what there is."""
    sent = _board(20, gyro_noise_counts=4.0)
    raw, _ = _capture(_lines(sent, "register"))
    np.testing.assert_array_equal(raw, sent)
    raw, _ = _capture(_lines(sent, "documented"))
    np.testing.assert_array_equal(raw, sent)


@pytest.mark.parametrize("line", [
    "AcX = -1234 | AcY = 567 | AcZ = 16000 | Tmp = 24.71 | GyX = -300 | GyY = 12 | GyZ = 45",
    "ax:-1234,ay:567,az:16000,gx:-300,gy:12,gz:45",
])
def test_labelled_sketch_output_is_refused_naming_the_format(line):
    """The two most copied MPU-6050 sketch outputs, a name before every value: refused after
    the first 100 lines with what they are and what to print instead."""
    from imucal.device.sources import NoSamplesInLines

    with pytest.raises(NoSamplesInLines) as err:
        _capture([line + "\r\n"] * 120)
    msg = str(err.value)
    assert "each value has its name before it" in msg and "print the values alone" in msg
    assert "\n" not in msg
