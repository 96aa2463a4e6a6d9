// MPU-9250 accelerometer/gyro driver (register map RM-MPU-9250A-00): reset, clock, DLPF,
// sample-rate divider, full-scale ranges, latched data-ready interrupt with the I2C bypass on (so
// the AK8963 answers at 0x0C), and the 14-byte burst read of the measurements.
#ifndef IMU_BRIDGE_MPU9250_H
#define IMU_BRIDGE_MPU9250_H

#include <stdint.h>

#include "i2c_bus.h"

namespace mpu9250 {
const uint8_t ADDRESS_AD0_LOW = 0x68;
const uint8_t ADDRESS_AD0_HIGH = 0x69;
const uint8_t SMPLRT_DIV = 0x19;
const uint8_t CONFIG = 0x1A;
const uint8_t GYRO_CONFIG = 0x1B;
const uint8_t ACCEL_CONFIG = 0x1C;
const uint8_t ACCEL_CONFIG2 = 0x1D;
const uint8_t INT_PIN_CFG = 0x37;
const uint8_t INT_ENABLE = 0x38;
const uint8_t INT_STATUS = 0x3A;
const uint8_t ACCEL_XOUT_H = 0x3B;
const uint8_t PWR_MGMT_1 = 0x6B;
const uint8_t WHO_AM_I = 0x75;

const uint8_t PWR_RESET = 0x80;
const uint8_t PWR_CLOCK_PLL = 0x01;
const uint8_t INT_PIN_LATCHED_BYPASS = 0x22;  // LATCH_INT_EN | BYPASS_EN, active high push-pull
const uint8_t INT_RAW_DATA_READY = 0x01;      // INT_ENABLE and INT_STATUS bit 0
const uint8_t WHO_AM_I_MPU9250 = 0x71;
const uint8_t WHO_AM_I_MPU9255 = 0x73;
const uint8_t MOTION_BYTES = 14;  // accel xyz, temperature, gyro xyz, big-endian
}  // namespace mpu9250

// What the host can change without reflashing (SET_RATE, SET_RANGES).
struct ImuConfig {
  uint8_t smplrt_div;     // sample rate = 1 kHz / (1 + smplrt_div)
  uint8_t gyro_fs_code;   // 0..3: 250, 500, 1000, 2000 deg/s
  uint8_t accel_fs_code;  // 0..3: 2, 4, 8, 16 g
  uint8_t dlpf_cfg;       // 1..6; the accel DLPF (ACCEL_CONFIG2) gets the same value
};

// One burst of measurements in sensor counts and MPU-9250 axes.
struct MotionReading {
  int16_t accel[3];
  int16_t temperature;
  int16_t gyro[3];
};

enum MpuInitResult : uint8_t {
  MPU_INIT_OK = 0,
  MPU_INIT_NO_ANSWER,  // nobody at 0x68 or 0x69
  MPU_INIT_FAILED,     // answered, but a later write or read-back failed
};

class Mpu9250 {
 public:
  explicit Mpu9250(I2cBus &bus) : bus_(bus) {}

  // Full initialisation (about 110 ms): find the address, reset, PLL clock, WHO_AM_I, config,
  // latched INT + bypass, data-ready interrupt. Leaves no data-ready pending.
  MpuInitResult init(const ImuConfig &config);
  // Write rate, DLPF and ranges, read them back, and clear any data-ready latched before.
  bool apply_config(const ImuConfig &config);
  // Read the configuration back; false on a bus error, else *matches tells whether the sensor
  // still holds it (a power glitch resets the registers).
  bool check_config(const ImuConfig &config, bool *matches);
  // Re-assert INT_PIN_CFG (bypass on) before talking to the AK8963.
  bool enable_bypass();

  bool read_int_status(uint8_t *status);
  bool read_motion(MotionReading *m);
  // INT_STATUS and the measurements in one 15-byte burst (INT_STATUS is 0x3A, data from 0x3B).
  bool read_status_and_motion(uint8_t *status, MotionReading *m);

  uint8_t who_am_i() const { return who_am_i_; }
  uint8_t address() const { return address_; }
  bool known_chip() const {
    return who_am_i_ == mpu9250::WHO_AM_I_MPU9250 || who_am_i_ == mpu9250::WHO_AM_I_MPU9255;
  }

 private:
  bool write(uint8_t reg, uint8_t value) { return bus_.write_reg(address_, reg, value) == I2C_OK; }
  bool read(uint8_t reg, uint8_t *dst, uint8_t n) {
    return bus_.read_regs(address_, reg, dst, n) == I2C_OK;
  }
  static void expected_config(const ImuConfig &config, uint8_t regs[5]);

  I2cBus &bus_;
  uint8_t address_ = mpu9250::ADDRESS_AD0_LOW;
  uint8_t who_am_i_ = 0;
};

#endif  // IMU_BRIDGE_MPU9250_H
