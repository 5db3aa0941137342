"""The device side: the serial frame protocol, sample sources (serial binary/text, Linux I2C,
simulated), and the capture loop that writes sessions."""
