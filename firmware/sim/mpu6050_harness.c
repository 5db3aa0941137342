/*
 * Runs the imucal firmware (an ATmega328P ELF) in simavr at 16 MHz with a virtual MPU-6050 at
 * 0x68 on the TWI bus and UART0 on a pseudo-terminal (/tmp/simavr-uart0), so that
 * `imucal capture` records the emulated Arduino as it would a real one.
 *
 * The UART bridge is the harness's own and lossless: bytes the AVR sends are written to the pty
 * master from the emulation loop, which waits (pausing emulated time) when the reader is slow,
 * so a busy host never loses bytes that a real USB link would carry; bytes from the host are fed
 * to the AVR one every 100 µs of emulated time.
 *
 * The virtual MPU-6050 models the registers the firmware uses: WHO_AM_I, PWR_MGMT_1,
 * SMPLRT_DIV, CONFIG (DLPF), GYRO_CONFIG, ACCEL_CONFIG, FIFO_EN, USER_CTRL (FIFO enable and
 * reset), INT_STATUS (FIFO overflow, cleared on read), FIFO_COUNT and FIFO_R_W (reads pop the
 * 1024-byte queue), and the data registers. Its samples come from a file of 14-byte records
 * (accel x y z, temperature, gyro x y z; big-endian int16, as the chip's FIFO holds them),
 * one every sample period of the emulated clock (1 or 8 kHz / (1 + SMPLRT_DIV)), so the rate is
 * exact in emulated time however fast the host runs.
 *
 * usage: mpu6050_harness FIRMWARE.elf SAMPLES.bin [-t emulated_seconds] [-w wall_seconds]
 *                        [-s status_file]
 * Stops by itself after the emulated time, the wall-clock limit, or half a second of emulated
 * time after the last sample; writes the final register values to the status file.
 */
#define _DEFAULT_SOURCE
#define _XOPEN_SOURCE 600
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"

#define PTY_LINK "/tmp/simavr-uart0"

#define MPU_ADDR 0x68
#define FIFO_SIZE 1024

typedef struct {
	avr_t *avr;
	avr_irq_t *irq;
	uint8_t regs[256];
	uint8_t reg;
	int selected;
	int index;
	uint8_t fifo[FIFO_SIZE];
	int head, count;
	int overflow_flag;
	long overflows;
	uint8_t *samples;
	long total, produced;
	avr_cycle_count_t done_at;
} mpu_t;

static mpu_t mpu;
static volatile int stop_requested = 0;
static int pty_master = -1;
static uint8_t tx[4096];
static int tx_len = 0;

static void flush_tx(void) {
	int off = 0;
	while (off < tx_len && !stop_requested) {
		ssize_t w = write(pty_master, tx + off, tx_len - off);
		if (w > 0) {
			off += (int)w;
		} else if (w < 0 && (errno == EAGAIN || errno == EINTR)) {
			struct pollfd p = {pty_master, POLLOUT, 0};
			poll(&p, 1, 100);  /* the reader is slow: wait, emulated time paused */
		} else {
			break;  /* EIO: nobody has the port open; drop, as a real link would */
		}
	}
	tx_len = 0;
}

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	tx[tx_len++] = (uint8_t)value;
	if (tx_len == (int)sizeof(tx)) flush_tx();
}

static int open_pty(char *name, size_t size) {
	int m = posix_openpt(O_RDWR | O_NOCTTY);
	if (m < 0 || grantpt(m) || unlockpt(m)) return -1;
	snprintf(name, size, "%s", ptsname(m));
	int sl = open(name, O_RDWR | O_NOCTTY);
	if (sl >= 0) {
		struct termios t;
		tcgetattr(sl, &t);
		cfmakeraw(&t);
		tcsetattr(sl, TCSANOW, &t);
		close(sl);
	}
	fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK);
	unlink(PTY_LINK);
	if (symlink(name, PTY_LINK)) perror(PTY_LINK);
	return m;
}

static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static void fifo_reset(mpu_t *m) { m->head = m->count = 0; }

static void fifo_push(mpu_t *m, const uint8_t *b, int n) {
	for (int i = 0; i < n; i++) {
		if (m->count == FIFO_SIZE) {  /* full: the oldest byte is overwritten */
			m->head = (m->head + 1) % FIFO_SIZE;
			m->count--;
			m->overflow_flag = 1;
		}
		m->fifo[(m->head + m->count) % FIFO_SIZE] = b[i];
		m->count++;
	}
}

static uint8_t fifo_pop(mpu_t *m) {
	if (!m->count) return 0;
	uint8_t v = m->fifo[m->head];
	m->head = (m->head + 1) % FIFO_SIZE;
	m->count--;
	return v;
}

static double period_us(mpu_t *m) {
	int dlpf = m->regs[0x1A] & 7;
	double base = (dlpf == 0 || dlpf == 7) ? 125.0 : 1000.0;
	return base * (1 + m->regs[0x19]);
}

static avr_cycle_count_t sample_tick(avr_t *avr, avr_cycle_count_t when, void *param) {
	mpu_t *m = (mpu_t *)param;
	int fifo_on = (m->regs[0x6A] & 0x40) && (m->regs[0x23] == 0xF8);
	int awake = !(m->regs[0x6B] & 0x40);
	if (awake && m->produced < m->total) {
		const uint8_t *s = m->samples + 14 * m->produced;
		memcpy(m->regs + 0x3B, s, 14);  /* data registers follow the sample clock */
		if (fifo_on) {
			int had = m->overflow_flag;
			fifo_push(m, s, 14);
			if (m->overflow_flag && !had) m->overflows++;
			m->produced++;
		}
	} else if (m->produced >= m->total && !m->done_at) {
		m->done_at = when;
	}
	return when + (avr_cycle_count_t)(period_us(m) * avr->frequency / 1e6);
}

static void reset_regs(mpu_t *m) {
	memset(m->regs, 0, sizeof(m->regs));
	m->regs[0x6B] = 0x40;  /* SLEEP after reset */
	m->regs[0x75] = MPU_ADDR;
	fifo_reset(m);
	m->overflow_flag = 0;
}

static void write_reg(mpu_t *m, uint8_t reg, uint8_t v) {
	if (reg == 0x6B && (v & 0x80)) {  /* DEVICE_RESET */
		reset_regs(m);
		return;
	}
	if (reg == 0x6A && (v & 0x04)) {  /* FIFO_RESET (self-clearing) */
		fifo_reset(m);
		m->overflow_flag = 0;
		v &= ~0x04;
	}
	if (reg == 0x75) return;  /* read only */
	m->regs[reg] = v;
}

static uint8_t read_reg(mpu_t *m, uint8_t reg) {
	switch (reg) {
	case 0x3A: {
		uint8_t v = m->overflow_flag ? 0x10 : 0x00;
		m->overflow_flag = 0;
		return v;
	}
	case 0x72: return (m->count >> 8) & 0xFF;
	case 0x73: return m->count & 0xFF;
	case 0x74: return fifo_pop(m);
	default: return m->regs[reg];
	}
}

static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	mpu_t *m = (mpu_t *)param;
	avr_twi_msg_irq_t v;
	v.u.v = value;
	if (v.u.twi.msg & TWI_COND_STOP) m->selected = 0;
	if (v.u.twi.msg & TWI_COND_START) {
		m->selected = 0;
		m->index = 0;
		if ((v.u.twi.addr >> 1) == MPU_ADDR) {
			m->selected = v.u.twi.addr;
			avr_raise_irq(m->irq + TWI_IRQ_INPUT,
				      avr_twi_irq_msg(TWI_COND_ACK, m->selected, 1));
		}
	}
	if (!m->selected) return;
	if (v.u.twi.msg & TWI_COND_WRITE) {
		avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, m->selected, 1));
		if (m->index == 0) {
			m->reg = v.u.twi.data;
		} else {
			write_reg(m, m->reg, v.u.twi.data);
			if (m->reg != 0x74) m->reg++;
		}
		m->index++;
	}
	if (v.u.twi.msg & TWI_COND_READ) {
		uint8_t data = read_reg(m, m->reg);
		if (m->reg != 0x74) m->reg++;
		avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, m->selected, data));
	}
}

static const char *irq_names[2] = {
	[TWI_IRQ_INPUT] = "8>mpu6050.out",
	[TWI_IRQ_OUTPUT] = "32<mpu6050.in",
};

int main(int argc, char **argv) {
	if (argc < 3) {
		fprintf(stderr, "usage: %s FIRMWARE.elf SAMPLES.bin [-t s] [-w s] [-s status]\n", argv[0]);
		return 2;
	}
	double emu_s = 10.0, wall_s = 60.0;
	const char *status_path = NULL;
	for (int i = 3; i + 1 < argc; i += 2) {
		if (!strcmp(argv[i], "-t")) emu_s = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "-w")) wall_s = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "-s")) status_path = argv[i + 1];
	}
	FILE *f = fopen(argv[2], "rb");
	if (!f) { perror(argv[2]); return 2; }
	fseek(f, 0, SEEK_END);
	long size = ftell(f);
	fseek(f, 0, SEEK_SET);
	memset(&mpu, 0, sizeof(mpu));
	mpu.samples = malloc(size > 0 ? size : 1);
	if (fread(mpu.samples, 1, size, f) != (size_t)size) { perror("read"); return 2; }
	fclose(f);
	mpu.total = size / 14;

	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(argv[1], &fw) != 0) { fprintf(stderr, "cannot read %s\n", argv[1]); return 2; }
	avr_t *avr = avr_make_mcu_by_name("atmega328p");
	if (!avr) { fprintf(stderr, "no atmega328p core\n"); return 2; }
	avr_init(avr);
	avr_load_firmware(avr, &fw);
	avr->frequency = 16000000;
	mpu.avr = avr;
	reset_regs(&mpu);

	mpu.irq = avr_alloc_irq(&avr->irq_pool, 0, 2, irq_names);
	avr_irq_register_notify(mpu.irq + TWI_IRQ_OUTPUT, twi_hook, &mpu);
	avr_connect_irq(mpu.irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), mpu.irq + TWI_IRQ_OUTPUT);
	avr_cycle_timer_register_usec(avr, 1000, sample_tick, &mpu);

	char slave[64];
	pty_master = open_pty(slave, sizeof(slave));
	if (pty_master < 0) { perror("pty"); return 2; }
	avr_irq_t *uart_out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
	avr_irq_t *uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	avr_irq_register_notify(uart_out, uart_out_hook, NULL);
	uint32_t flags = 0;  /* the bytes go to the pty only, not echoed on the console */
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
	flags &= ~AVR_UART_FLAG_STDIO;
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	printf("harness: UART0 on %s (%s), %ld samples\n", slave, PTY_LINK, mpu.total);
	fflush(stdout);
	uint8_t rx[256];
	int rx_len = 0, rx_pos = 0;
	avr_cycle_count_t next_rx = 0, next_flush = 0;

	signal(SIGTERM, on_signal);
	signal(SIGINT, on_signal);
	struct timespec t0, t1;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	avr_cycle_count_t limit = (avr_cycle_count_t)(emu_s * avr->frequency);
	int state = cpu_Running;
	long iter = 0;
	while (state != cpu_Done && state != cpu_Crashed && !stop_requested) {
		state = avr_run(avr);
		if (avr->cycle >= next_flush) {  /* every 0.1 ms of emulated time */
			next_flush = avr->cycle + 1600;
			if (tx_len) flush_tx();
			if (rx_pos == rx_len) {
				ssize_t r = read(pty_master, rx, sizeof(rx));
				rx_len = r > 0 ? (int)r : 0;
				rx_pos = 0;
			}
		}
		if (rx_pos < rx_len && avr->cycle >= next_rx) {
			avr_raise_irq(uart_in, rx[rx_pos++]);
			next_rx = avr->cycle + 1600;
		}
		if (avr->cycle > limit) break;
		if (mpu.done_at && avr->cycle > mpu.done_at + avr->frequency / 2) break;
		if (++iter % 100000 == 0) {
			clock_gettime(CLOCK_MONOTONIC, &t1);
			if ((t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec) > wall_s) break;
		}
	}
	clock_gettime(CLOCK_MONOTONIC, &t1);
	double wall = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
	double emu = (double)avr->cycle / avr->frequency;
	if (status_path) {
		FILE *s = fopen(status_path, "w");
		if (s) {
			fprintf(s, "SMPLRT_DIV %d\nCONFIG %d\nGYRO_CONFIG %d\nACCEL_CONFIG %d\nFIFO_EN %d\n"
				"USER_CTRL %d\nPWR_MGMT_1 %d\nproduced %ld\noverflows %ld\nemulated_s %.6f\n"
				"wall_s %.6f\n", mpu.regs[0x19], mpu.regs[0x1A], mpu.regs[0x1B], mpu.regs[0x1C],
				mpu.regs[0x23], mpu.regs[0x6A], mpu.regs[0x6B], mpu.produced, mpu.overflows,
				emu, wall);
			fclose(s);
		}
	}
	printf("harness: %.3f s emulated in %.3f s (%.2f× real time), %ld samples, %ld overflows\n",
	       emu, wall, emu / (wall > 0 ? wall : 1), mpu.produced, mpu.overflows);
	flush_tx();
	unlink(PTY_LINK);
	fflush(stdout);
	_exit(0);
}
