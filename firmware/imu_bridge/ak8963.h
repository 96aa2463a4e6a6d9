// AK8963 magnetometer driver, reached through the MPU-9250's I2C bypass at 0x0C: soft reset,
// WIA check, fuse-ROM sensitivity adjustment (ASA), 16-bit continuous 100 Hz mode, and the
// ST1 -> data -> ST2 read sequence with the overrun and overflow flags.
#ifndef IMU_BRIDGE_AK8963_H
#define IMU_BRIDGE_AK8963_H

#include <stdint.h>

#include "i2c_bus.h"

namespace ak8963 {
const uint8_t ADDRESS = 0x0C;
const uint8_t WIA = 0x00;
const uint8_t ST1 = 0x02;
const uint8_t HXL = 0x03;  // HXL..HZH little-endian, then ST2 (0x09)
const uint8_t CNTL1 = 0x0A;
const uint8_t CNTL2 = 0x0B;
const uint8_t ASAX = 0x10;

const uint8_t WIA_VALUE = 0x48;
const uint8_t MODE_POWER_DOWN = 0x00;
const uint8_t MODE_FUSE_ROM = 0x0F;
const uint8_t MODE_CONTINUOUS_100HZ_16BIT = 0x16;
const uint8_t SOFT_RESET = 0x01;
const uint8_t ST1_DRDY = 0x01;
const uint8_t ST1_DOR = 0x02;
const uint8_t ST2_HOFL = 0x08;
const uint8_t ASA_NONE = 128;  // (ASA - 128) / 256 + 1 = 1
}  // namespace ak8963

enum MagInitResult : uint8_t {
  MAG_INIT_OK = 0,
  MAG_INIT_NO_ANSWER,  // nothing at 0x0C
  MAG_INIT_WRONG_ID,   // answered with a WIA other than 0x48
  MAG_INIT_FAILED,     // a later step failed
};

enum MagReadResult : uint8_t {
  MAG_NOT_READY = 0,  // ST1.DRDY clear: no new measurement yet
  MAG_READ,           // a new measurement was read (and released by reading ST2)
  MAG_BUS_ERROR,
};

class Ak8963 {
 public:
  explicit Ak8963(I2cBus &bus) : bus_(bus) { forget(); }

  // About 50 ms (10 ms between mode changes). On failure the chip counts as absent.
  MagInitResult init();
  // ST1; if DRDY, the six data bytes and ST2 in one burst. On MAG_READ, mag holds the counts
  // (AK8963 axes) and *flags the PROTO_MAG_OVERRUN / PROTO_MAG_OVERFLOW bits that apply.
  MagReadResult read(int16_t mag[3], uint8_t *flags);
  // Back to the absent values INFO reports (WIA 0, ASA 128, mode 0).
  void forget();

  uint8_t wia() const { return wia_; }
  const uint8_t *asa() const { return asa_; }
  uint8_t mode() const { return mode_; }

 private:
  bool write(uint8_t reg, uint8_t value) {
    return bus_.write_reg(ak8963::ADDRESS, reg, value) == I2C_OK;
  }
  bool read_regs(uint8_t reg, uint8_t *dst, uint8_t n) {
    return bus_.read_regs(ak8963::ADDRESS, reg, dst, n) == I2C_OK;
  }
  bool set_mode(uint8_t mode);

  I2cBus &bus_;
  uint8_t wia_;
  uint8_t asa_[3];
  uint8_t mode_;
};

#endif  // IMU_BRIDGE_AK8963_H
