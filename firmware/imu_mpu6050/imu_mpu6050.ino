// igen bench IMU: Arduino Uno + MPU6050 (I2C), streaming binary gyro frames to the host.
//
// The paper's bench (section IV-A, Fig. 6) reads the frame's angular velocity Omega from an
// MPU6050 through an Arduino Uno. This sketch configures the sensor (gyro full scale, digital
// low-pass filter, sample-rate divider), waits for each new sample (INT pin on D2, or polling
// INT_STATUS when USE_INT_PIN is 0), reads it in one 14-byte burst and sends a frame:
//
//   0xA5 0x5A | seq u16 | t_us u32 | cfg u8 | gyro x,y,z i16 | [accel x,y,z i16] | CRC-16/CCITT u16
//
// little-endian, CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over everything between the sync
// word and the CRC. cfg = FS_SEL | AFS_SEL << 2 | DLPF_CFG << 4 | accel_present << 7. The format
// is documented byte by byte in firmware/README.md and decoded by igen_cli/bench/imu_protocol.py.
//
// Host commands (4 bytes): 0xC5, opcode, value, opcode ^ value ^ 0xFF
//   'G' gyro FS_SEL 0..3   'A' accel AFS_SEL 0..3   'L' DLPF_CFG 0..6   'D' SMPLRT_DIV 0..255
//   'X' accel in frames 0/1                          'S' streaming 0 (stop) / 1 (start)
//
// Wiring: MPU6050 VCC 5V (GY-521 board has a regulator), GND, SDA A4, SCL A5, INT D2, AD0 GND (0x68).

#include <Wire.h>

#ifndef BAUD
#define BAUD 1000000UL  // exact on the Uno's 16 MHz clock (U2X, UBRR = 1); 115200 is 2.1 % fast
#endif
#ifndef USE_INT_PIN
#define USE_INT_PIN 1
#endif

const uint8_t MPU = 0x68;
const uint8_t REG_SMPLRT_DIV = 0x19, REG_CONFIG = 0x1A, REG_GYRO_CONFIG = 0x1B, REG_ACCEL_CONFIG = 0x1C,
              REG_INT_PIN_CFG = 0x37, REG_INT_ENABLE = 0x38, REG_INT_STATUS = 0x3A, REG_ACCEL_XOUT_H = 0x3B,
              REG_PWR_MGMT_1 = 0x6B;

uint8_t fsSel = 0, afsSel = 0, dlpfCfg = 1, rateDiv = 0;  // 1 kHz, 188 Hz DLPF, +-250 deg/s
bool accelOn = false, streaming = true;
uint16_t seq = 0;
volatile bool dataReady = false;
volatile uint32_t readyMicros = 0;

void writeReg(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(MPU);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

uint8_t readRegs(uint8_t reg, uint8_t *buf, uint8_t n) {
  Wire.beginTransmission(MPU);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return 0;  // repeated start
  uint8_t got = Wire.requestFrom(MPU, n);
  for (uint8_t i = 0; i < got; i++) buf[i] = Wire.read();
  return got;
}

void applyConfig() {
  writeReg(REG_CONFIG, dlpfCfg & 0x07);
  writeReg(REG_SMPLRT_DIV, rateDiv);
  writeReg(REG_GYRO_CONFIG, (fsSel & 0x03) << 3);
  writeReg(REG_ACCEL_CONFIG, (afsSel & 0x03) << 3);
}

void onDataReady() {
  readyMicros = micros();
  dataReady = true;
}

uint16_t crc16(const uint8_t *data, uint8_t n) {
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 0; i < n; i++) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t b = 0; b < 8; b++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

void put16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
void put32(uint8_t *p, uint32_t v) { for (uint8_t i = 0; i < 4; i++) p[i] = (v >> (8 * i)) & 0xFF; }

void handleCommands() {
  static uint8_t cmd[4];
  static uint8_t n = 0;
  while (Serial.available()) {
    uint8_t c = Serial.read();
    if (n == 0 && c != 0xC5) continue;  // resynchronize on the start byte
    cmd[n++] = c;
    if (n < 4) continue;
    n = 0;
    if ((uint8_t)(cmd[1] ^ cmd[2] ^ 0xFF) != cmd[3]) continue;  // check byte
    uint8_t v = cmd[2];
    switch (cmd[1]) {
      case 'G': if (v <= 3) fsSel = v; break;
      case 'A': if (v <= 3) afsSel = v; break;
      case 'L': if (v <= 6) dlpfCfg = v; break;
      case 'D': rateDiv = v; break;
      case 'X': accelOn = v != 0; break;
      case 'S': streaming = v != 0; break;
      default: continue;
    }
    applyConfig();
  }
}

void setup() {
  Serial.begin(BAUD);
  Wire.begin();
  Wire.setClock(400000);  // fast mode: the 14-byte burst takes ~0.4 ms
  writeReg(REG_PWR_MGMT_1, 0x80);  // device reset
  delay(100);
  writeReg(REG_PWR_MGMT_1, 0x01);  // wake, clock = PLL on gyro X (datasheet recommendation)
  delay(10);
  applyConfig();
  writeReg(REG_INT_PIN_CFG, 0x10);  // active high, push-pull, 50 us pulse, cleared by any read
  writeReg(REG_INT_ENABLE, 0x01);   // DATA_RDY_EN
#if USE_INT_PIN
  pinMode(2, INPUT);
  attachInterrupt(digitalPinToInterrupt(2), onDataReady, RISING);
#endif
}

void loop() {
  handleCommands();
#if USE_INT_PIN
  if (!dataReady) return;
  noInterrupts();
  uint32_t t = readyMicros;
  dataReady = false;
  interrupts();
#else
  uint8_t status;
  if (readRegs(REG_INT_STATUS, &status, 1) != 1 || !(status & 0x01)) return;
  uint32_t t = micros();
#endif
  uint8_t raw[14];  // accel x,y,z | temperature | gyro x,y,z, big-endian registers
  if (readRegs(REG_ACCEL_XOUT_H, raw, 14) != 14 || !streaming) return;

  uint8_t frame[23];
  frame[0] = 0xA5;
  frame[1] = 0x5A;
  put16(frame + 2, seq++);  // counts every sample, sent or not: the host sees lost frames as gaps
  put32(frame + 4, t);
  frame[8] = (fsSel & 3) | (afsSel & 3) << 2 | (dlpfCfg & 7) << 4 | (accelOn ? 0x80 : 0);
  uint8_t n = 9;
  for (uint8_t i = 0; i < 3; i++) { frame[n++] = raw[9 + 2 * i]; frame[n++] = raw[8 + 2 * i]; }  // gyro LE
  if (accelOn)
    for (uint8_t i = 0; i < 3; i++) { frame[n++] = raw[1 + 2 * i]; frame[n++] = raw[2 * i]; }  // accel LE
  put16(frame + n, crc16(frame + 2, n - 2));
  n += 2;
  if (Serial.availableForWrite() >= n) Serial.write(frame, n);  // never block: drop, the seq shows it
}
