#include "mpu9250.h"

#include <Arduino.h>

using namespace mpu9250;

// SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG, ACCEL_CONFIG2 (0x19..0x1D) for a config.
void Mpu9250::expected_config(const ImuConfig &config, uint8_t regs[5]) {
  regs[0] = config.smplrt_div;
  regs[1] = config.dlpf_cfg & 0x07;                  // FIFO_MODE 0, EXT_SYNC off
  regs[2] = (uint8_t)((config.gyro_fs_code & 3) << 3);   // FCHOICE_B 00: DLPF in use
  regs[3] = (uint8_t)((config.accel_fs_code & 3) << 3);  // no self-test
  regs[4] = config.dlpf_cfg & 0x07;                  // ACCEL_FCHOICE_B 0, A_DLPF_CFG
}

MpuInitResult Mpu9250::init(const ImuConfig &config) {
  const uint8_t candidates[2] = {ADDRESS_AD0_LOW, ADDRESS_AD0_HIGH};
  uint8_t id = 0;
  bool found = false;
  for (uint8_t i = 0; i < 2 && !found; i++) {
    address_ = candidates[i];
    found = read(WHO_AM_I, &id, 1);
  }
  if (!found) {
    address_ = ADDRESS_AD0_LOW;
    who_am_i_ = 0;
    return MPU_INIT_NO_ANSWER;
  }
  who_am_i_ = id;
  if (!write(PWR_MGMT_1, PWR_RESET)) return MPU_INIT_FAILED;
  delay(100);  // registers back to their reset values
  if (!write(PWR_MGMT_1, PWR_CLOCK_PLL)) return MPU_INIT_FAILED;
  delay(10);
  if (!read(WHO_AM_I, &id, 1)) return MPU_INIT_FAILED;
  who_am_i_ = id;
  if (!write(INT_PIN_CFG, INT_PIN_LATCHED_BYPASS) || !write(INT_ENABLE, INT_RAW_DATA_READY))
    return MPU_INIT_FAILED;
  uint8_t pins[2];
  if (!read(INT_PIN_CFG, pins, 2) || pins[0] != INT_PIN_LATCHED_BYPASS ||
      pins[1] != INT_RAW_DATA_READY)
    return MPU_INIT_FAILED;
  return apply_config(config) ? MPU_INIT_OK : MPU_INIT_FAILED;
}

bool Mpu9250::apply_config(const ImuConfig &config) {
  uint8_t regs[5];
  expected_config(config, regs);
  // One register per transaction: nothing relies on write auto-increment.
  for (uint8_t i = 0; i < 5; i++)
    if (!write(SMPLRT_DIV + i, regs[i])) return false;
  bool matches = false;
  if (!check_config(config, &matches) || !matches) return false;
  uint8_t status;
  return read_int_status(&status);  // drop a data-ready latched under the old settings
}

bool Mpu9250::check_config(const ImuConfig &config, bool *matches) {
  uint8_t expected[5], actual[5], pins[2];
  expected_config(config, expected);
  if (!read(SMPLRT_DIV, actual, 5) || !read(INT_PIN_CFG, pins, 2)) return false;
  *matches = pins[0] == INT_PIN_LATCHED_BYPASS && pins[1] == INT_RAW_DATA_READY;
  for (uint8_t i = 0; i < 5; i++)
    if (actual[i] != expected[i]) *matches = false;
  return true;
}

bool Mpu9250::enable_bypass() { return write(INT_PIN_CFG, INT_PIN_LATCHED_BYPASS); }

bool Mpu9250::read_int_status(uint8_t *status) { return read(INT_STATUS, status, 1); }

static void unpack_motion(const uint8_t *raw, MotionReading *m) {
  // Registers are big-endian, high byte first.
  for (uint8_t i = 0; i < 3; i++) {
    m->accel[i] = (int16_t)((uint16_t)raw[2 * i] << 8 | raw[2 * i + 1]);
    m->gyro[i] = (int16_t)((uint16_t)raw[8 + 2 * i] << 8 | raw[9 + 2 * i]);
  }
  m->temperature = (int16_t)((uint16_t)raw[6] << 8 | raw[7]);
}

bool Mpu9250::read_motion(MotionReading *m) {
  uint8_t raw[MOTION_BYTES];
  if (!read(ACCEL_XOUT_H, raw, MOTION_BYTES)) return false;
  unpack_motion(raw, m);
  return true;
}

bool Mpu9250::read_status_and_motion(uint8_t *status, MotionReading *m) {
  uint8_t raw[1 + MOTION_BYTES];
  if (!read(INT_STATUS, raw, 1 + MOTION_BYTES)) return false;
  *status = raw[0];
  unpack_motion(raw + 1, m);
  return true;
}
