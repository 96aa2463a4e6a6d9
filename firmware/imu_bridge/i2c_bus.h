// Checked I2C register access on top of the Wire library: every transaction's status is
// checked, bounded by a timeout, and every failure is counted with what failed.
#ifndef IMU_BRIDGE_I2C_BUS_H
#define IMU_BRIDGE_I2C_BUS_H

#include <stdint.h>

// Result codes: 1..5 are Wire.endTransmission()'s (5 = timeout), 6 a short read.
enum I2cResult : uint8_t {
  I2C_OK = 0,
  I2C_TOO_LONG = 1,
  I2C_NACK_ADDRESS = 2,
  I2C_NACK_DATA = 3,
  I2C_OTHER = 4,
  I2C_TIMEOUT = 5,
  I2C_SHORT_READ = 6,
};

class I2cBus {
 public:
  // 400 kHz, and a per-wait timeout after which the TWI hardware is reset, so no transaction
  // can hang the firmware even with SDA or SCL held low.
  static const uint32_t CLOCK_HZ = 400000;
  static const uint32_t TIMEOUT_US = 5000;

  void begin();
  I2cResult write_reg(uint8_t address, uint8_t reg, uint8_t value);
  // Burst read of n <= 32 consecutive registers from reg (repeated start, auto-increment).
  I2cResult read_regs(uint8_t address, uint8_t reg, uint8_t *dst, uint8_t n);
  // Free a bus that a slave holds: release the TWI, clock SCL until SDA is high (at most 9
  // pulses), send a STOP, and start the TWI again.
  void recover();

  uint32_t errors() const { return errors_; }
  uint8_t last_result() const { return last_result_; }
  uint8_t last_address() const { return last_address_; }
  uint8_t last_reg() const { return last_reg_; }

 private:
  I2cResult fail(I2cResult result, uint8_t address, uint8_t reg);

  uint32_t errors_ = 0;
  uint8_t last_result_ = I2C_OK;
  uint8_t last_address_ = 0;
  uint8_t last_reg_ = 0;
};

#endif  // IMU_BRIDGE_I2C_BUS_H
