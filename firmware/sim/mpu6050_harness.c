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
 * Honest timing (simavr 1.6 gets both wrong; docs/serial-protocol.md, "Rate ceilings"):
 * - UART transmit: the USART's double buffer is modelled here from UBRR0, U2X0 and the frame
 *   format (start + data + parity if enabled + stop bits): a byte written to an idle transmitter
 *   leaves UDR at once (UDRE stays set), the next waits for the shift register, so back-to-back
 *   bytes take exactly one frame each (10 µs at 1 Mbaud 8N1). simavr's own transmit pump is
 *   cancelled.
 * - TWI: every bus step simavr schedules (START, address or data byte with its ACK) is re-timed
 *   from TWBR/TWPS: SCL = F_CPU / (16 + 2 TWBR 4^TWPS); a byte with its ACK takes 9 SCL periods,
 *   a (repeated) START one, a STOP and the bus-free time before the next START one more.
 *
 * The virtual MPU-6050 behaves like the chip (register map RM-MPU-6000A rev 4.2) where a reader
 * can get it wrong:
 * - registers the firmware uses: WHO_AM_I (-W: a clone's value), PWR_MGMT_1 (reset, sleep),
 *   SMPLRT_DIV, CONFIG (DLPF), GYRO_CONFIG, ACCEL_CONFIG, FIFO_EN, USER_CTRL, INT_STATUS, the
 *   data registers;
 * - a sample clock from wake (1 or 8 kHz / (1 + SMPLRT_DIV)) on the emulator's cycle timers, so
 *   the rate is exact in emulated time however fast the host runs; record k of the samples file
 *   (14 bytes: accel x y z, temperature, gyro x y z, big-endian int16, the FIFO's order) is the
 *   true signal at tick k since the first wake, sampling or not;
 * - above 1 kHz the accelerometer (1 kHz output) repeats its value until its next 1 ms update;
 * - after wake the gyro carries a settling transient: +3000 LSB decaying with τ = 10 ms;
 * - the 1024-byte FIFO overwrites its oldest *bytes* when full (so it loses its 14-byte
 *   alignment) and raises INT_STATUS.FIFO_OFLOW, which only a read of INT_STATUS clears —
 *   FIFO_RESET does not; the chip keeps sampling during a transfer;
 * - FIFO_COUNT is latched when FIFO_COUNTH is read; reading an empty FIFO repeats the last byte;
 * - -C ppm puts the sample clock off the AVR's crystal (a real chip's is, by up to about 1 %).
 *
 * A run is deterministic in emulated time but for one thing: when the host's first bytes come
 * (how soon it opened the pty and wrote, which a busy machine delays), and with that the phase
 * of the firmware's loop against the sample clock. -H s makes that fixed too: the emulation
 * waits at s seconds of emulated time until the host has written, and its bytes reach the AVR
 * from that instant, so the same host commands give the same run bit for bit.
 * The status file counts, after the resets that followed an overflow, the FIFO re-enables
 * (enables_after_overflow) and those with a sample taken while the FIFO_EN write was on the bus,
 * from its START to its data byte (enable_races): a sample the chip did not put in the FIFO,
 * though a reader timing the write cannot tell it from the next one.
 *
 * usage: mpu6050_harness FIRMWARE.elf SAMPLES.bin [-t emulated_seconds] [-w wall_seconds]
 *                        [-s status_file] [-W who_am_i] [-C clock_ppm] [-H hold_seconds]
 * Stops by itself after the emulated time, the wall-clock limit, or half a second of emulated
 * time after the last sample; writes the final register values and counts to the status file.
 */
#define _DEFAULT_SOURCE
#define _XOPEN_SOURCE 600
#include <errno.h>
#include <math.h>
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
	int overflow_flag;      /* INT_STATUS.FIFO_OFLOW: cleared by reading INT_STATUS only */
	int episode;            /* the FIFO has overwritten data since its last reset */
	long overflows;         /* overflow episodes: first overwrite after a reset */
	long overwritten;       /* samples (whole or part) the chip overwrote */
	uint8_t who_am_i;
	uint16_t latched_count;
	uint8_t last_byte;
	int awake;
	avr_cycle_count_t wake_at, accel_at;
	int have_accel;
	uint8_t accel[6];
	uint8_t *samples;
	long total, tick, pushed;
	avr_cycle_count_t done_at;
	avr_cycle_count_t read_from, fifo_read_cycles;
	long fifo_reads;
	double clock_ppm;          /* the chip's sample clock error against the AVR's crystal */
	double phase;              /* the fraction of a cycle the sample clock carries */
	long streaming_overflows;  /* overflow episodes a reader saw (it read the count during them) */
	int episode_seen;
	avr_cycle_count_t started_at;  /* the START of the transfer on the bus */
	avr_cycle_count_t sampled_at;  /* the last sample's tick */
	int reset_after_overflow;      /* the last FIFO_RESET followed an overflow */
	long enables_after_overflow;   /* FIFO_EN set again after such a reset */
	long enable_races;             /* ... with a sample taken while that write was on the bus */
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

static int uart_wrote = 0;  /* set by the hook, handled after the instruction (uart_retime) */

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	uart_wrote = 1;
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

static void fifo_reset(mpu_t *m) { m->head = m->count = 0; m->episode = m->episode_seen = 0; }

static void fifo_push(mpu_t *m, const uint8_t *b, int n) {
	for (int i = 0; i < n; i++) {
		if (m->count == FIFO_SIZE) {  /* full: the oldest byte is overwritten */
			m->head = (m->head + 1) % FIFO_SIZE;
			m->count--;
			m->overflow_flag = 1;
			if (!m->episode) m->overflows++;
			if (!m->episode || i == 0) m->overwritten++;
			m->episode = 1;
		}
		m->fifo[(m->head + m->count) % FIFO_SIZE] = b[i];
		m->count++;
	}
}

static uint8_t fifo_pop(mpu_t *m) {
	if (!m->count) return m->last_byte;  /* empty: the last byte again */
	m->last_byte = m->fifo[m->head];
	m->head = (m->head + 1) % FIFO_SIZE;
	m->count--;
	return m->last_byte;
}

static double period_us(mpu_t *m) {
	int dlpf = m->regs[0x1A] & 7;
	double base = (dlpf == 0 || dlpf == 7) ? 125.0 : 1000.0;
	return base * (1 + m->regs[0x19]);
}

#define GYRO_TRANSIENT_LSB 3000.0
#define SETTLE_TAU_S 0.010

static avr_cycle_count_t sample_tick(avr_t *avr, avr_cycle_count_t when, void *param) {
	mpu_t *m = (mpu_t *)param;
	int fifo_on = (m->regs[0x6A] & 0x40) && (m->regs[0x23] == 0xF8);
	avr_cycle_count_t ms = avr->frequency / 1000;
	if (m->awake && m->tick < m->total) {
		uint8_t s[14];
		memcpy(s, m->samples + 14 * m->tick, 14);
		m->tick++;
		m->sampled_at = when;
		/* the accelerometer updates every 1 ms: faster ticks repeat its last value */
		if (!m->have_accel || when - m->accel_at >= ms) {
			m->accel_at = when - (when - m->wake_at) % ms;
			memcpy(m->accel, s, 6);
			m->have_accel = 1;
		}
		memcpy(s, m->accel, 6);
		double bump = GYRO_TRANSIENT_LSB *
			exp(-(double)(when - m->wake_at) / avr->frequency / SETTLE_TAU_S);
		for (int k = 4; k < 7; k++) {  /* the gyro settling after wake */
			long v = (int16_t)((s[2 * k] << 8) | s[2 * k + 1]) + lround(bump);
			if (v > 32767) v = 32767;
			s[2 * k] = (uint8_t)((uint16_t)v >> 8);
			s[2 * k + 1] = (uint8_t)v;
		}
		memcpy(m->regs + 0x3B, s, 14);  /* data registers follow the sample clock */
		if (fifo_on) {
			fifo_push(m, s, 14);
			m->pushed++;
		}
	} else if (m->tick >= m->total && !m->done_at) {
		m->done_at = when;
	}
	m->phase += period_us(m) * (1.0 + 1e-6 * m->clock_ppm) * avr->frequency / 1e6;
	avr_cycle_count_t step = (avr_cycle_count_t)m->phase;
	m->phase -= (double)step;
	return when + step;
}

static void reset_regs(mpu_t *m) {
	memset(m->regs, 0, sizeof(m->regs));
	m->regs[0x6B] = 0x40;  /* SLEEP after reset */
	m->regs[0x75] = m->who_am_i;
	fifo_reset(m);
	m->overflow_flag = 0;
	m->awake = 0;
}

static void write_reg(mpu_t *m, uint8_t reg, uint8_t v) {
	if (reg == 0x6B && (v & 0x80)) {  /* DEVICE_RESET */
		reset_regs(m);
		return;
	}
	if (reg == 0x6B) {
		int awake = !(v & 0x40);
		if (awake && !m->awake) {  /* wake: the sample clock and the gyro start */
			m->wake_at = m->avr->cycle;
			m->have_accel = 0;
		}
		m->awake = awake;
	}
	if (reg == 0x23 && v == 0xF8 && m->regs[0x23] != 0xF8 && m->reset_after_overflow) {
		/* the FIFO takes samples again from here: one taken while this write was on the bus
		 * (from its START) is not in it, though a reader timing the write cannot tell */
		m->enables_after_overflow++;
		if (m->awake && m->sampled_at >= m->started_at) m->enable_races++;
		m->reset_after_overflow = 0;
	}
	if (reg == 0x6A && (v & 0x04)) {  /* FIFO_RESET (self-clearing): the flag stays */
		m->reset_after_overflow = m->episode;
		fifo_reset(m);
		v &= ~0x04;
	}
	if (reg == 0x75) return;  /* read only */
	m->regs[reg] = v;
}

static uint8_t read_reg(mpu_t *m, uint8_t reg) {
	if (m->episode && !m->episode_seen && (reg == 0x3A || reg == 0x72 || reg == 0x74)) {
		m->streaming_overflows++;  /* an overflow a reader was there to see */
		m->episode_seen = 1;
	}
	switch (reg) {
	case 0x3A: {
		uint8_t v = m->overflow_flag ? 0x10 : 0x00;
		m->overflow_flag = 0;
		return v;
	}
	case 0x72:  /* reading the high byte latches the count */
		m->latched_count = (uint16_t)m->count;
		return (m->latched_count >> 8) & 0xFF;
	case 0x73: return m->latched_count & 0xFF;
	case 0x74: return fifo_pop(m);
	default: return m->regs[reg];
	}
}

static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	mpu_t *m = (mpu_t *)param;
	avr_twi_msg_irq_t v;
	v.u.v = value;
	if ((v.u.twi.msg & TWI_COND_STOP) && m->selected && m->reg == 0x74 && m->read_from) {
		m->fifo_reads++;  /* a FIFO burst: from its first START to the STOP */
		m->fifo_read_cycles += m->avr->cycle - m->read_from;
	}
	if (v.u.twi.msg & TWI_COND_STOP) { m->selected = 0; m->read_from = 0; }
	if (v.u.twi.msg & TWI_COND_START) {
		m->selected = 0;
		m->index = 0;
		if ((v.u.twi.addr >> 1) == MPU_ADDR) {
			if (!m->read_from) m->read_from = m->avr->cycle;
			m->started_at = m->avr->cycle;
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

/* ---- honest bus timing ---------------------------------------------------------------------- */

static avr_io_t *find_io(avr_t *avr, const char *kind) {
	for (avr_io_t *io = avr->io_port; io; io = io->next)
		if (io->kind && !strcmp(io->kind, kind)) return io;
	return NULL;
}

static avr_cycle_timer_slot_t *find_timer(avr_t *avr, void *param, avr_cycle_timer_t not_this) {
	for (avr_cycle_timer_slot_t *t = avr->cycle_timers.timer; t; t = t->next)
		if (t->param == param && t->timer != not_this) return t;
	return NULL;
}

typedef struct {
	avr_twi_t *twi;
	avr_cycle_timer_t simavr_step;  /* simavr's step timer, fired by ours at the honest time */
	avr_cycle_count_t stopped_at;
	avr_cycle_count_t owed;       /* a step simavr completed at once: added to the next one */
	uint8_t last_twsr;
	int touched;                  /* TWCR was written by the last instruction */
	long steps;
} twi_timing_t;

static twi_timing_t twt;

static avr_cycle_count_t scl_cycles(avr_t *avr, avr_twi_t *p) {
	uint8_t twps = avr->data[p->r_twsr] & 3;
	return 16 + 2 * (avr_cycle_count_t)avr->data[p->r_twbr] * (1u << (2 * twps));
}

static avr_cycle_count_t twi_step_cycles(avr_t *avr, uint8_t state) {
	avr_cycle_count_t scl = scl_cycles(avr, twt.twi);
	if (state == 0x10) return scl;  /* repeated START */
	if (state == 0x08) {  /* START: after a STOP, the STOP and the bus-free time first */
		avr_cycle_count_t free_at = twt.stopped_at + 2 * scl;
		return free_at > avr->cycle + scl ? free_at - avr->cycle : scl;
	}
	return 9 * scl;  /* a byte and its ACK */
}

static void twcr_written(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) {
	(void)addr;
	(void)param;
	twt.touched = 1;
	if (v & 0x10) twt.stopped_at = avr->cycle;  /* TWSTO: a STOP goes out */
}

static avr_cycle_count_t twi_fire(avr_t *avr, avr_cycle_count_t when, void *param) {
	twt.simavr_step(avr, when, param);
	twt.last_twsr = avr->data[twt.twi->r_twsr] & 0xF8;
	return 0;
}

/* After an instruction that wrote TWCR: the bus step simavr scheduled (1 µs a bit, whatever the
 * clock) or completed at once is given its time at the configured SCL. */
static void twi_retime(avr_t *avr) {
	avr_twi_t *p = twt.twi;
	twt.touched = 0;
	uint8_t twsr = avr->data[p->r_twsr] & 0xF8;
	if (twsr != twt.last_twsr && twsr != 0xF8)  /* done at once: the time goes on the next */
		twt.owed += twi_step_cycles(avr, twsr);
	twt.last_twsr = twsr;
	avr_cycle_timer_slot_t *t = find_timer(avr, p, twi_fire);
	if (!t) return;
	twt.simavr_step = t->timer;
	avr_cycle_count_t at = avr->cycle + twi_step_cycles(avr, p->next_twstate) + twt.owed;
	twt.owed = 0;
	avr_cycle_timer_cancel(avr, t->timer, p);
	avr_cycle_timer_register(avr, at - avr->cycle, twi_fire, p);
	twt.steps++;
}

typedef struct {
	avr_uart_t *uart;
	avr_cycle_timer_t simavr_pump;  /* simavr's transmit pump, found at the first byte */
	avr_cycle_count_t shift_until;  /* the shift register sends until then */
	int udr_full;                   /* bytes waiting for the shift register (1: UDR full) */
	long bytes;
	avr_cycle_count_t frame;
	avr_cycle_timer_t prev_fn;
} uart_timing_t;

static uart_timing_t ut;

static avr_cycle_count_t uart_frame_cycles(avr_t *avr, avr_uart_t *u) {
	uint16_t ubrr = avr->data[u->ubrrl.reg] | (avr->data[u->ubrrh.reg] << 8);
	uint8_t a = avr->data[u->r_ucsra], c = avr->data[u->r_ucsrc];
	int u2x = (a >> 1) & 1;
	int data_bits = 5 + ((c >> 1) & 3);
	int parity = ((c >> 4) & 3) ? 1 : 0;
	int stop = 1 + ((c >> 3) & 1);
	return (avr_cycle_count_t)(ubrr + 1) * (u2x ? 8 : 16) * (1 + data_bits + parity + stop);
}

static avr_cycle_count_t uart_shift_done(avr_t *avr, avr_cycle_count_t when, void *param) {
	(void)when;
	(void)param;
	if (ut.udr_full) {  /* UDR moves into the shift register: UDR is free again */
		ut.udr_full--;
		ut.shift_until = avr->cycle + ut.frame;
		if (!ut.udr_full) avr_raise_interrupt(avr, &ut.uart->udrc);
		return ut.shift_until;
	}
	avr_raise_interrupt(avr, &ut.uart->txc);  /* all sent */
	return 0;
}

/* After an instruction that wrote UDR0: the byte enters the double buffer. */
static void uart_retime(avr_t *avr) {
	avr_uart_t *u = ut.uart;
	uart_wrote = 0;
	ut.bytes++;

	if (!ut.simavr_pump) {  /* the timer simavr's UDR write just registered is its pump */
		avr_cycle_timer_slot_t *t = find_timer(avr, u, ut.prev_fn);
		if (t) ut.simavr_pump = t->timer;
	}
	if (ut.simavr_pump) avr_cycle_timer_cancel(avr, ut.simavr_pump, u);
	u->tx_cnt = 0;
	ut.frame = uart_frame_cycles(avr, u);
	if (avr->cycle >= ut.shift_until && !ut.udr_full) {  /* idle: straight to the shifter */
		ut.shift_until = avr->cycle + ut.frame;
		avr_raise_interrupt(avr, &u->udrc);
		avr_cycle_timer_cancel(avr, uart_shift_done, NULL);
		avr_cycle_timer_register(avr, ut.frame, uart_shift_done, NULL);
	} else {  /* waits in UDR until the shift register is free */
		ut.udr_full++;
		avr_clear_interrupt(avr, &u->udrc);
		if (ut.udr_full == 1) {
			avr_cycle_timer_cancel(avr, uart_shift_done, NULL);
			avr_cycle_timer_register(avr, ut.shift_until > avr->cycle ?
						 ut.shift_until - avr->cycle : 1, uart_shift_done, NULL);
		}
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
	double emu_s = 10.0, wall_s = 60.0, hold_s = -1.0;
	uint8_t who = MPU_ADDR;
	const char *status_path = NULL;
	for (int i = 3; i + 1 < argc; i += 2) {
		if (!strcmp(argv[i], "-t")) emu_s = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "-w")) wall_s = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "-s")) status_path = argv[i + 1];
		else if (!strcmp(argv[i], "-W")) who = (uint8_t)strtol(argv[i + 1], NULL, 0);
		else if (!strcmp(argv[i], "-C")) mpu.clock_ppm = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "-H")) hold_s = atof(argv[i + 1]);
	}
	FILE *f = fopen(argv[2], "rb");
	if (!f) { perror(argv[2]); return 2; }
	fseek(f, 0, SEEK_END);
	long size = ftell(f);
	fseek(f, 0, SEEK_SET);
	double ppm = mpu.clock_ppm;
	memset(&mpu, 0, sizeof(mpu));
	mpu.clock_ppm = ppm;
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
	mpu.who_am_i = who;
	reset_regs(&mpu);

	mpu.irq = avr_alloc_irq(&avr->irq_pool, 0, 2, irq_names);
	avr_irq_register_notify(mpu.irq + TWI_IRQ_OUTPUT, twi_hook, &mpu);
	avr_connect_irq(mpu.irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), mpu.irq + TWI_IRQ_OUTPUT);
	avr_cycle_timer_register_usec(avr, 1000, sample_tick, &mpu);
	twt.twi = (avr_twi_t *)find_io(avr, "twi");
	ut.uart = (avr_uart_t *)find_io(avr, "uart");
	if (!twt.twi || !ut.uart || ut.uart->name != '0') { fprintf(stderr, "no TWI/UART0\n"); return 2; }
	avr_register_io_write(avr, twt.twi->r_twcr, twcr_written, NULL);  /* after simavr's */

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
	/* -H: the host's first bytes reach the AVR at this emulated instant exactly (the emulation
	 * waits there for them), so that a run does not depend on how soon the host wrote */
	int held = hold_s < 0;
	avr_cycle_count_t hold_at = held ? 0 : (avr_cycle_count_t)llround(hold_s * avr->frequency);

	signal(SIGTERM, on_signal);
	signal(SIGINT, on_signal);
	struct timespec t0, t1;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	avr_cycle_count_t limit = (avr_cycle_count_t)(emu_s * avr->frequency);
	int state = cpu_Running;
	long iter = 0;
	while (state != cpu_Done && state != cpu_Crashed && !stop_requested) {
		state = avr_run(avr);
		if (uart_wrote) uart_retime(avr);
		if (ut.udr_full && avr_regbit_get(avr, ut.uart->udrc.raised))
			avr_clear_interrupt(avr, &ut.uart->udrc);  /* UDR is still full */
		if (twt.touched) twi_retime(avr);
		if (avr->cycle >= next_flush) {  /* every 0.1 ms of emulated time */
			next_flush = avr->cycle + 1600;
			if (tx_len) flush_tx();
			if (held && rx_pos == rx_len) {
				ssize_t r = read(pty_master, rx, sizeof(rx));
				rx_len = r > 0 ? (int)r : 0;
				rx_pos = 0;
			}
		}
		if (!held && avr->cycle >= hold_at) {
			while (!stop_requested) {
				ssize_t r = read(pty_master, rx, sizeof(rx));
				if (r > 0) {
					rx_len = (int)r;
					rx_pos = 0;
					break;
				}
				usleep(1000);
			}
			held = 1;
		}
		if (rx_pos < rx_len && avr->cycle >= next_rx) {
			avr_raise_irq(uart_in, rx[rx_pos++]);
			next_rx = avr->cycle + 1600;
			if (!ut.prev_fn) {  /* the receive pump: not to be taken for the transmit one */
				avr_cycle_timer_slot_t *t = find_timer(avr, ut.uart, NULL);
				if (t) ut.prev_fn = t->timer;
			}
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
				"USER_CTRL %d\nPWR_MGMT_1 %d\nticks %ld\npushed %ld\noverflows %ld\n"
				"streaming_overflows %ld\n"
				"overwritten %ld\nscl_hz %.0f\nuart_frame_us %.3f\nuart_bytes %ld\n"
				"twi_steps %ld\nfifo_read_us %.1f\nenables_after_overflow %ld\n"
				"enable_races %ld\nemulated_s %.6f\nwall_s %.6f\n",
				mpu.regs[0x19], mpu.regs[0x1A], mpu.regs[0x1B], mpu.regs[0x1C],
				mpu.regs[0x23], mpu.regs[0x6A], mpu.regs[0x6B], mpu.tick, mpu.pushed,
				mpu.overflows, mpu.streaming_overflows, mpu.overwritten,
				(double)avr->frequency / scl_cycles(avr, twt.twi),
				1e6 * ut.frame / avr->frequency, ut.bytes, twt.steps,
				mpu.fifo_reads ? 1e6 * mpu.fifo_read_cycles / mpu.fifo_reads / avr->frequency : 0.0,
				mpu.enables_after_overflow, mpu.enable_races, emu, wall);
			fclose(s);
		}
	}
	printf("harness: %.3f s emulated in %.3f s (%.2f× real time), %ld samples, %ld overflows\n",
	       emu, wall, emu / (wall > 0 ? wall : 1), mpu.tick, mpu.overflows);
	flush_tx();
	unlink(PTY_LINK);
	fflush(stdout);
	_exit(0);
}
