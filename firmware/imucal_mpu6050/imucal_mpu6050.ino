// imucal firmware for an MPU-6050 on an Arduino (Uno, Nano, Mega): configures the sensor from
// the host's commands, reads its FIFO in bursts and sends every sample as a binary frame with a
// sample counter, a timestamp and a CRC. Protocol: docs/serial-protocol.md. Plain core + Wire.
//
// What the chip does and this firmware relies on (register map RM-MPU-6000A rev 4.2):
// - a full FIFO overwrites its oldest bytes, so after an overflow it is misaligned: a burst is
//   only known good when INT_STATUS reads clean after it; an overflowed FIFO is reset whole;
// - FIFO_RESET leaves INT_STATUS.FIFO_OFLOW set; reading INT_STATUS clears it, so it is read
//   after every reset (or a flag raised just before the reset would discard the next burst);
// - the sample clock keeps running through a reset: the samples lost are counted on that clock
//   (the tick grid below), so the counter is the chip's sample number, gaps included;
// - the gyro settles ≈ 30 ms after wake: streaming starts 100 ms after wake, and the first
//   sample is dropped (as the Linux inv_mpu6050 driver does).

#include <Wire.h>
#include <util/atomic.h>
#include <util/crc16.h>

#define FW_VERSION "imucal02"
#ifndef IMUCAL_BAUD
#define IMUCAL_BAUD 1000000UL  // exact on a 16 MHz AVR with U2X (UBRR = 1)
#endif
#ifndef IMUCAL_I2C_HZ
#define IMUCAL_I2C_HZ 400000UL  // the MPU-6050's fast mode; 100000UL for long wires
#endif

static const uint8_t REG_SMPLRT_DIV = 0x19, REG_CONFIG = 0x1A, REG_GYRO_CONFIG = 0x1B,
                     REG_ACCEL_CONFIG = 0x1C, REG_FIFO_EN = 0x23, REG_INT_STATUS = 0x3A,
                     REG_USER_CTRL = 0x6A, REG_PWR_MGMT_1 = 0x6B, REG_FIFO_COUNTH = 0x72,
                     REG_FIFO_R_W = 0x74, REG_WHO_AM_I = 0x75;
static const uint8_t T_SAMPLE = 0x01, T_CONFIG = 0x02, T_STATUS = 0x03;
static const uint8_t SAMPLE_BYTES = 14;
static const uint16_t FIFO_BYTES = 1024;
static const uint16_t SETTLE_MS = 100;

static uint8_t addr = 0x68;
static uint8_t accelRange = 2;    // g
static uint16_t gyroRange = 250;  // deg/s
static uint8_t dlpf = 3;
static uint8_t smplrtDiv = 9;
static uint8_t whoAmI = 0;
static bool running = false;
static uint32_t counter = 0;  // the chip's sample number of the next sample sent
static uint32_t overflows = 0;
static uint32_t lost = 0;
static uint32_t wokeMs = 0;
static char line[48];
static uint8_t lineLen = 0;

// ---- UART0, the firmware's own: a frame byte costs the main loop a few cycles (the core's
// Serial.write() costs about as long as the byte takes on the wire at 1 Mbaud), and the frames
// drain from a 512-byte queue by interrupt while the I2C bus works.
#if defined(USART0_RX_vect)
#define RX_VECT USART0_RX_vect
#define UDRE_VECT USART0_UDRE_vect
#else
#define RX_VECT USART_RX_vect
#define UDRE_VECT USART_UDRE_vect
#endif

static const uint16_t QUEUE = 512;  // a power of two
static uint8_t queue[QUEUE];
static volatile uint16_t qHead = 0, qTail = 0;
static volatile uint8_t rxBuf[64];
static volatile uint8_t rxHead = 0, rxTail = 0;

ISR(RX_VECT) {
  uint8_t c = UDR0;
  uint8_t next = (rxHead + 1) & 63;
  if (next != rxTail) {
    rxBuf[rxHead] = c;
    rxHead = next;
  }
}

ISR(UDRE_VECT) {
  if (qTail == qHead) {
    UCSR0B &= ~_BV(UDRIE0);  // all sent
    return;
  }
  UDR0 = queue[qTail];
  qTail = (qTail + 1) & (QUEUE - 1);
}

static void uartBegin(uint32_t baud) {
  uint16_t ubrr = (F_CPU / 4 / baud - 1) / 2;  // U2X: as the core's Serial.begin() chooses
  UCSR0A = _BV(U2X0);
  UBRR0H = ubrr >> 8;
  UBRR0L = ubrr & 0xFF;
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8N1
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

static int uartRead() {
  if (rxHead == rxTail) return -1;
  uint8_t c = rxBuf[rxTail];
  rxTail = (rxTail + 1) & 63;
  return c;
}

static uint16_t queueTail() {
  uint16_t t;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = qTail; }
  return t;
}

static void sendFrame(uint8_t type, const uint8_t *payload, uint8_t len) {
  uint8_t f[4 + 22 + 2];  // the longest frame (SAMPLE)
  f[0] = 0xA5;
  f[1] = 0x5A;
  f[2] = type;
  f[3] = len;
  memcpy(f + 4, payload, len);
  // CRC-16/CCITT-FALSE of type, length and payload: the XMODEM update (poly 0x1021, MSB
  // first) from init 0xFFFF
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 2; i < 4 + len; i++) crc = _crc_xmodem_update(crc, f[i]);
  f[4 + len] = (uint8_t)(crc & 0xFF);
  f[5 + len] = (uint8_t)(crc >> 8);
  uint8_t n = 6 + len;
  while (((queueTail() - qHead - 1) & (QUEUE - 1)) < n) {}  // full: the interrupt drains it
  uint16_t h = qHead;
  for (uint8_t i = 0; i < n; i++) {
    queue[h] = f[i];
    h = (h + 1) & (QUEUE - 1);
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { qHead = h; }
  UCSR0B |= _BV(UDRIE0);  // once a frame: the interrupt streams it
}

static void put16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put32(uint8_t *p, uint32_t v) {
  for (uint8_t i = 0; i < 4; i++) p[i] = (v >> (8 * i)) & 0xFF;
}

// ---- registers -------------------------------------------------------------------------------
static void writeReg(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(addr);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

static uint8_t readBytes(uint8_t reg, uint8_t n, uint8_t *out) {
  Wire.beginTransmission(addr);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return 0;
  uint8_t got = Wire.requestFrom(addr, n);
  for (uint8_t i = 0; i < got; i++) out[i] = Wire.read();
  return got;
}

static uint8_t readReg(uint8_t reg) {
  uint8_t v = 0;
  readBytes(reg, 1, &v);
  return v;
}

static uint32_t latchFromUs, latchToUs;  // the last FIFO count was latched between these

static uint16_t fifoCount() {
  uint8_t cnt[2] = {0, 0};
  Wire.beginTransmission(addr);
  Wire.write(REG_FIFO_COUNTH);
  if (Wire.endTransmission(false) != 0) return 0xFFFF;  // the address, then a repeated START
  // the chip latches the count as it sends the high byte, in this read: the bounds are the
  // read's alone, not the register address's write before it
  latchFromUs = micros();
  uint8_t got = Wire.requestFrom(addr, (uint8_t)2);
  latchToUs = micros();
  for (uint8_t i = 0; i < got && i < 2; i++) cnt[i] = Wire.read();
  if (got != 2) return 0xFFFF;
  return ((uint16_t)cnt[0] << 8) | cnt[1];
}

static uint32_t fifoOnUs;    // samples taken before this are not in the FIFO after a reset
static uint32_t fifoOnToUs;  // ... and the sample before the first in it was taken before this

static void resetFifo() {
  writeReg(REG_FIFO_EN, 0x00);
  writeReg(REG_USER_CTRL, 0x04);  // FIFO_RESET
  writeReg(REG_USER_CTRL, 0x40);  // FIFO_EN
  fifoOnUs = micros();
  writeReg(REG_FIFO_EN, 0xF8);    // temperature, gyro x y z, accelerometer: 14 bytes a sample
  fifoOnToUs = micros() + 4;      // (micros() counts in steps of 4 µs)
  readReg(REG_INT_STATUS);        // FIFO_RESET leaves the overflow flag: reading clears it
}

static uint8_t afsSel(uint8_t g) { return g == 16 ? 3 : g == 8 ? 2 : g == 4 ? 1 : 0; }
static uint8_t fsSel(uint16_t d) { return d == 2000 ? 3 : d == 1000 ? 2 : d == 500 ? 1 : 0; }

static void configure() {
  writeReg(REG_PWR_MGMT_1, 0x80);  // device reset
  delay(100);
  writeReg(REG_PWR_MGMT_1, 0x01);  // wake, PLL with the X gyro as clock
  wokeMs = millis();
  whoAmI = readReg(REG_WHO_AM_I);
  writeReg(REG_SMPLRT_DIV, smplrtDiv);
  writeReg(REG_CONFIG, dlpf & 0x07);
  writeReg(REG_GYRO_CONFIG, fsSel(gyroRange) << 3);
  writeReg(REG_ACCEL_CONFIG, afsSel(accelRange) << 3);
  resetFifo();
}

static void sendConfig() {
  uint8_t p[20] = {0};
  memcpy(p, FW_VERSION, 8);
  p[8] = accelRange;
  put16(p + 9, gyroRange);
  p[11] = dlpf;
  p[12] = smplrtDiv;
  p[13] = addr;
  p[14] = whoAmI;
  put32(p + 15, IMUCAL_BAUD);
  p[19] = (uint8_t)(IMUCAL_I2C_HZ / 10000UL);
  sendFrame(T_CONFIG, p, 20);
}

static void sendStatus() {
  uint8_t p[9];
  put32(p, overflows);
  put32(p + 4, lost);
  p[8] = 0;
  sendFrame(T_STATUS, p, 9);
}

static uint32_t periodUs() {
  uint32_t base = (dlpf == 0 || dlpf == 7) ? 125UL : 1000UL;  // 8 kHz or 1 kHz gyro output
  return base * (1UL + smplrtDiv);
}

// ---- the chip's sample clock, seen from micros() ----------------------------------------------
// tick(k) = when sample k was taken. Every FIFO count bounds the tick of the newest sample in it
// (taken before the count was latched, the next one after); the bounds of one tick, carried
// along the nominal period, narrow down the grid. When they contradict each other (the chip's
// clock differs from the Arduino's), the newest bounds win.
static uint32_t gridIdx = 0;     // the sample number the bounds are for
static uint32_t gridLo = 0, gridHi = 0;  // tick(gridIdx) is in (gridLo, gridHi]
static bool gridKnown = false;

static void gridMove(uint32_t k) {  // carry the bounds to sample k (k >= gridIdx)
  uint32_t d = (k - gridIdx) * periodUs();
  gridLo += d;
  gridHi += d;
  gridIdx = k;
}

// sample k was taken at or before `hi` and sample k + 1 after `lo`
static void gridObserve(uint32_t k, uint32_t lo, uint32_t hi) {
  uint32_t P = periodUs();
  uint32_t newLo = lo - P, newHi = hi;  // bounds on tick(k)
  if (gridKnown && (int32_t)(k - gridIdx) >= 0) {
    gridMove(k);
    if ((int32_t)(newLo - gridLo) > 0) gridLo = newLo;
    if ((int32_t)(newHi - gridHi) < 0) gridHi = newHi;
    if ((int32_t)(gridHi - gridLo) >= 0) return;
  }
  gridIdx = k;  // first, or contradicting: start again from this observation
  gridLo = newLo;
  gridHi = newHi;
  gridKnown = true;
}

static uint32_t tickUs(uint32_t k) {  // the best estimate of tick(k)
  uint32_t mid = gridLo + (gridHi - gridLo) / 2;
  return mid + (uint32_t)((int32_t)(k - gridIdx) * (int32_t)periodUs());
}

// After a reset: waits for the first sample and returns its sample number on the grid (or
// `fallback` if the grid is unknown or nothing arrives).
static uint32_t firstAfterReset(uint32_t fallback) {
  uint32_t P = periodUs();
  uint32_t start = micros(), prevFrom = fifoOnUs;
  while ((uint32_t)(micros() - start) < 3 * P + 2000UL) {
    uint16_t count = fifoCount();
    if (count == 0xFFFF) break;
    if (count >= SAMPLE_BYTES) {
      uint8_t c = count / SAMPLE_BYTES;
      // the first new sample was taken after the previous count began and, c - 1 periods
      // before the newest, before this count ended; the one after the newest after this count
      // began (c periods after the first); the one before the first before the FIFO_EN write
      // ended. All of them: a sample taken during that write (not in the FIFO) fits the first
      // two as well as the one after it does (tests/test_emulation.py, the race)
      uint32_t lo = prevFrom, hi = latchToUs - (uint32_t)(c - 1) * P;
      uint32_t lo2 = latchFromUs - (uint32_t)c * P, hi2 = fifoOnToUs + P;
      if ((int32_t)(lo2 - lo) > 0) lo = lo2;
      if ((int32_t)(hi2 - hi) < 0) hi = hi2;
      uint32_t k = fallback;
      if (gridKnown) {  // the sample number whose place on the grid overlaps (lo, hi] most
        int32_t d = (int32_t)(lo + (hi - lo) / 2 - tickUs(gridIdx));
        uint32_t k0 = gridIdx + (d >= 0 ? d + (int32_t)P / 2 : d - (int32_t)P / 2) / (int32_t)P;
        int32_t best = INT32_MIN;
        for (uint32_t j = k0 - 1; j != k0 + 2; j++) {
          uint32_t off = (uint32_t)((int32_t)(j - gridIdx) * (int32_t)P);
          uint32_t gl = gridLo + off, gh = gridHi + off;
          uint32_t a = (int32_t)(gl - lo) > 0 ? gl : lo, b = (int32_t)(gh - hi) < 0 ? gh : hi;
          int32_t overlap = (int32_t)(b - a);
          if (overlap > best) {
            best = overlap;
            k = j;
          }
        }
      }
      gridObserve(k + c - 1, lo + (uint32_t)c * P, latchToUs);
      return k;
    }
    prevFrom = latchFromUs;
  }
  return fallback;
}

static void startStreaming() {
  while ((uint32_t)(millis() - wokeMs) < SETTLE_MS) {}  // the gyro settles after wake
  resetFifo();
  gridKnown = false;
  counter = 0;
  firstAfterReset(0);
  uint8_t first[SAMPLE_BYTES];
  readBytes(REG_FIFO_R_W, SAMPLE_BYTES, first);  // dropped, as the Linux driver does
  gridIdx -= 1;  // the dropped one was sample -1: the grid numbers the next one 0
  overflows = lost = 0;
  running = true;
}

static void command(char *s) {
  if (strncmp(s, "HELLO", 5) == 0) {
    configure();
    sendConfig();
  } else if (strncmp(s, "CFG", 3) == 0) {
    long a = 0, g = 0, d = 0, v = 0, ad = 0;
    if (sscanf(s + 3, "%ld %ld %ld %ld %ld", &a, &g, &d, &v, &ad) == 5) {
      accelRange = (uint8_t)a;
      gyroRange = (uint16_t)g;
      dlpf = (uint8_t)d;
      smplrtDiv = (uint8_t)v;
      addr = (uint8_t)ad;
    }
    configure();
    sendConfig();
  } else if (strncmp(s, "START", 5) == 0) {
    startStreaming();
  } else if (strncmp(s, "STOP", 4) == 0) {
    running = false;
  }
}

static void readCommands() {
  int r;
  while ((r = uartRead()) >= 0) {
    char c = (char)r;
    if (c == '\n' || c == '\r') {
      line[lineLen] = 0;
      if (lineLen) command(line);
      lineLen = 0;
    } else if (lineLen < sizeof(line) - 1) {
      line[lineLen++] = c;
    }
  }
}

static const uint8_t BURST = 16;  // samples read before they are checked and sent (224 bytes)
static uint8_t burst[BURST][SAMPLE_BYTES];

static void overflowed() {
  // The FIFO overflowed: its contents may be misaligned (1024 is not a multiple of 14), so all
  // of it is dropped. The samples lost are those the chip took from the next one to be sent up
  // to the first one after the reset, counted on the sample clock.
  overflows++;
  resetFifo();
  uint32_t next = firstAfterReset(counter + 1);
  if ((int32_t)(next - counter) > 0) {
    lost += next - counter;
    counter = next;
  }
  sendStatus();
}

static void readFifo() {
  uint16_t count = fifoCount();
  if (count == 0xFFFF) return;
  if (count >= FIFO_BYTES || count % SAMPLE_BYTES) {  // overflowed already: misaligned
    overflowed();
    return;
  }
  uint16_t total = count / SAMPLE_BYTES;
  if (total == 0) return;
  uint32_t fromUs = latchFromUs, toUs = latchToUs;
  uint8_t n = total > BURST ? BURST : (uint8_t)total;
  for (uint8_t i = 0; i < n; i += 2) {  // two samples a transfer (Wire's buffer holds 32 bytes)
    uint8_t k = (n - i) >= 2 ? 2 : 1;
    if (readBytes(REG_FIFO_R_W, k * SAMPLE_BYTES, burst[i]) != k * SAMPLE_BYTES) return;
  }
  // checked after reading: an overflow during the burst would have shifted what was read
  if (readReg(REG_INT_STATUS) & 0x10) {
    overflowed();
    return;
  }
  gridObserve(counter + total - 1, fromUs, toUs);  // the count was good: it bounds the grid
  for (uint8_t i = 0; i < n; i++) {
    uint8_t p[22];
    put32(p, counter);
    put32(p + 4, tickUs(counter));  // the sample's instant on the sample clock
    for (uint8_t k = 0; k < 7; k++) {  // big-endian registers → little-endian
      p[8 + 2 * k] = burst[i][2 * k + 1];
      p[9 + 2 * k] = burst[i][2 * k];
    }
    sendFrame(T_SAMPLE, p, 22);
    counter++;
  }
}

void setup() {
  uartBegin(IMUCAL_BAUD);
  Wire.begin();
  Wire.setClock(IMUCAL_I2C_HZ);
}

void loop() {
  readCommands();
  if (running) readFifo();
}
