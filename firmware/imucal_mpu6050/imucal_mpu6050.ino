// imucal firmware for an MPU-6050 on an Arduino (Uno, Nano, Mega): configures the sensor from
// the host's commands, reads its FIFO in bursts and sends every sample as a binary frame with a
// sample counter, a timestamp and a CRC. Protocol: docs/serial-protocol.md. Plain core + Wire.

#include <Wire.h>

#define FW_VERSION "imucal01"
#ifndef IMUCAL_BAUD
#define IMUCAL_BAUD 1000000UL  // exact on a 16 MHz AVR with U2X (UBRR = 1)
#endif

static const uint8_t REG_SMPLRT_DIV = 0x19, REG_CONFIG = 0x1A, REG_GYRO_CONFIG = 0x1B,
                     REG_ACCEL_CONFIG = 0x1C, REG_FIFO_EN = 0x23, REG_INT_STATUS = 0x3A,
                     REG_USER_CTRL = 0x6A, REG_PWR_MGMT_1 = 0x6B, REG_FIFO_COUNTH = 0x72,
                     REG_FIFO_R_W = 0x74, REG_WHO_AM_I = 0x75;
static const uint8_t T_SAMPLE = 0x01, T_CONFIG = 0x02, T_STATUS = 0x03;
static const uint8_t SAMPLE_BYTES = 14;

static uint8_t addr = 0x68;
static uint8_t accelRange = 2;    // g
static uint16_t gyroRange = 250;  // deg/s
static uint8_t dlpf = 3;
static uint8_t smplrtDiv = 9;
static uint8_t whoAmI = 0;
static bool running = false;
static uint32_t counter = 0;
static uint32_t overflows = 0;
static uint32_t lost = 0;
static uint32_t lastGoodUs = 0;  // time of the newest sample sent
static char line[48];
static uint8_t lineLen = 0;

static uint16_t crc16(const uint8_t *p, uint8_t n, uint16_t crc) {
  while (n--) {
    crc ^= (uint16_t)(*p++) << 8;
    for (uint8_t i = 0; i < 8; i++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

static void sendFrame(uint8_t type, const uint8_t *payload, uint8_t len) {
  uint8_t head[4] = {0xA5, 0x5A, type, len};
  uint16_t crc = crc16(head + 2, 2, 0xFFFF);
  crc = crc16(payload, len, crc);
  Serial.write(head, 4);
  Serial.write(payload, len);
  Serial.write((uint8_t)(crc & 0xFF));
  Serial.write((uint8_t)(crc >> 8));
}

static void put16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put32(uint8_t *p, uint32_t v) {
  for (uint8_t i = 0; i < 4; i++) p[i] = (v >> (8 * i)) & 0xFF;
}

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

static void resetFifo() {
  writeReg(REG_FIFO_EN, 0x00);
  writeReg(REG_USER_CTRL, 0x04);  // FIFO_RESET
  writeReg(REG_USER_CTRL, 0x40);  // FIFO_EN
  writeReg(REG_FIFO_EN, 0xF8);    // temperature, gyro x y z, accelerometer: 14 bytes a sample
}

static uint8_t afsSel(uint8_t g) { return g == 16 ? 3 : g == 8 ? 2 : g == 4 ? 1 : 0; }
static uint8_t fsSel(uint16_t d) { return d == 2000 ? 3 : d == 1000 ? 2 : d == 500 ? 1 : 0; }

static void configure() {
  writeReg(REG_PWR_MGMT_1, 0x80);  // device reset
  delay(100);
  writeReg(REG_PWR_MGMT_1, 0x01);  // wake, PLL with the X gyro as clock
  delay(10);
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
    resetFifo();
    lastGoodUs = micros();
    running = true;
  } else if (strncmp(s, "STOP", 4) == 0) {
    running = false;
  }
}

static void readCommands() {
  while (Serial.available()) {
    char c = (char)Serial.read();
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

static void overflowed(uint32_t now) {
  // The FIFO overflowed: its contents may be misaligned (1024 is not a multiple of 14), so all
  // of it is dropped. Every sample since the last one sent is lost; the counter skips them.
  uint32_t missed = (now - lastGoodUs + periodUs() / 2) / periodUs();
  if (missed == 0) missed = 1;
  overflows++;
  lost += missed;
  counter += missed;
  resetFifo();
  lastGoodUs = now;
  sendStatus();
}

static void readFifo() {
  uint32_t now = micros();
  uint8_t cnt[2];
  if (readBytes(REG_FIFO_COUNTH, 2, cnt) != 2) return;
  uint16_t total = (((uint16_t)cnt[0] << 8) | cnt[1]) / SAMPLE_BYTES;
  uint8_t n = total > BURST ? BURST : (uint8_t)total;
  for (uint8_t i = 0; i < n; i++) {
    if (readBytes(REG_FIFO_R_W, SAMPLE_BYTES, burst[i]) != SAMPLE_BYTES) return;
  }
  // checked after reading: an overflow during the burst would have shifted what was read
  if (readReg(REG_INT_STATUS) & 0x10) {
    overflowed(now);
    return;
  }
  uint32_t period = periodUs();
  for (uint8_t i = 0; i < n; i++) {
    uint8_t p[22];
    uint32_t t = now - (uint32_t)(total - 1 - i) * period;  // the sample's time, from its place
    put32(p, counter++);
    put32(p + 4, t);
    for (uint8_t k = 0; k < 7; k++) {  // big-endian registers → little-endian
      p[8 + 2 * k] = burst[i][2 * k + 1];
      p[9 + 2 * k] = burst[i][2 * k];
    }
    sendFrame(T_SAMPLE, p, 22);
    lastGoodUs = t;
  }
}

void setup() {
  Serial.begin(IMUCAL_BAUD);
  Wire.begin();
  Wire.setClock(400000);
}

void loop() {
  readCommands();
  if (running) readFifo();
}
