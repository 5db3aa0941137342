# Build with the Debian toolchain (gcc-avr, avr-libc, arduino-core-avr, arduino-mk):
#   make            → build-uno/imucal_mpu6050.hex
#   make upload     → flash an Uno on /dev/ttyACM0 (MONITOR_PORT=... to change)
#   make IMUCAL_FLAGS="-DIMUCAL_BAUD=500000UL -DIMUCAL_I2C_HZ=100000UL"  → another link speed
TARGET = imucal_mpu6050
BOARD_TAG = uno
ARDUINO_LIBS = Wire
CXXFLAGS_STD = -std=gnu++11 -DDECIMAL_DIG=17 $(IMUCAL_FLAGS)
include /usr/share/arduino/Arduino.mk
