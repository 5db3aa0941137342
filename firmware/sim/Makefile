# The simavr harness: Debian's simavr, libsimavr-dev and libelf-dev.
CFLAGS ?= -O2 -Wall -Wextra -Wno-unused-parameter
mpu6050_harness: mpu6050_harness.c
	$(CC) $(CFLAGS) -I/usr/include/simavr -I/usr/include/simavr/parts -o $@ $< \
		-lsimavr -lelf -lpthread -lutil -lm
clean:
	rm -f mpu6050_harness
