#include "i2c_bus.h"

#include <Arduino.h>
#include <Wire.h>

void I2cBus::begin() {
  Wire.begin();
  Wire.setClock(CLOCK_HZ);
  Wire.setWireTimeout(TIMEOUT_US, true);  // reset the TWI hardware when a wait times out
  Wire.clearWireTimeoutFlag();
}

I2cResult I2cBus::fail(I2cResult result, uint8_t address, uint8_t reg) {
  if (Wire.getWireTimeoutFlag()) {
    result = I2C_TIMEOUT;  // a short read caused by a timeout is reported as the timeout
    Wire.clearWireTimeoutFlag();
  }
  if (errors_ != 0xFFFFFFFFu) errors_++;
  last_result_ = result;
  last_address_ = address;
  last_reg_ = reg;
  return result;
}

I2cResult I2cBus::write_reg(uint8_t address, uint8_t reg, uint8_t value) {
  Wire.beginTransmission(address);
  Wire.write(reg);
  Wire.write(value);
  uint8_t status = Wire.endTransmission(true);
  if (status != 0) return fail(status <= I2C_TIMEOUT ? (I2cResult)status : I2C_OTHER, address, reg);
  return I2C_OK;
}

I2cResult I2cBus::read_regs(uint8_t address, uint8_t reg, uint8_t *dst, uint8_t n) {
  Wire.beginTransmission(address);
  Wire.write(reg);
  uint8_t status = Wire.endTransmission(false);  // repeated start: the pointer stays set
  // On a NACK the TWI driver sends STOP itself; on a timeout it resets the TWI hardware.
  if (status != 0) return fail(status <= I2C_TIMEOUT ? (I2cResult)status : I2C_OTHER, address, reg);
  uint8_t got = Wire.requestFrom(address, n, (uint8_t) true);
  if (got != n) {
    while (Wire.available()) Wire.read();
    return fail(I2C_SHORT_READ, address, reg);
  }
  for (uint8_t i = 0; i < n; i++) dst[i] = (uint8_t)Wire.read();
  return I2C_OK;
}

void I2cBus::recover() {
  Wire.end();
  // Open-drain by hand: drive low as OUTPUT 0, release as INPUT with the pull-up.
  pinMode(SDA, INPUT_PULLUP);
  pinMode(SCL, INPUT_PULLUP);
  delayMicroseconds(5);
  for (uint8_t i = 0; i < 9 && digitalRead(SDA) == LOW; i++) {
    digitalWrite(SCL, LOW);
    pinMode(SCL, OUTPUT);
    delayMicroseconds(5);
    pinMode(SCL, INPUT_PULLUP);
    delayMicroseconds(5);
  }
  // STOP: SDA rises while SCL is high.
  digitalWrite(SDA, LOW);
  pinMode(SDA, OUTPUT);
  delayMicroseconds(5);
  pinMode(SDA, INPUT_PULLUP);
  delayMicroseconds(5);
  begin();
}
