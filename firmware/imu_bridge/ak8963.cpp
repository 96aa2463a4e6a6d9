#include "ak8963.h"

#include <Arduino.h>

#include "protocol.h"

using namespace ak8963;

void Ak8963::forget() {
  wia_ = 0;
  asa_[0] = asa_[1] = asa_[2] = ASA_NONE;
  mode_ = 0;
}

bool Ak8963::set_mode(uint8_t mode) {
  if (!write(CNTL1, mode)) return false;
  delay(10);  // the AK8963 needs time between mode changes
  return true;
}

MagInitResult Ak8963::init() {
  forget();
  if (!write(CNTL2, SOFT_RESET)) return MAG_INIT_NO_ANSWER;
  delay(10);
  uint8_t id;
  if (!read_regs(WIA, &id, 1)) return MAG_INIT_FAILED;
  wia_ = id;
  if (id != WIA_VALUE) return MAG_INIT_WRONG_ID;
  uint8_t asa[3];
  if (!set_mode(MODE_POWER_DOWN) || !set_mode(MODE_FUSE_ROM) || !read_regs(ASAX, asa, 3) ||
      !set_mode(MODE_POWER_DOWN) || !set_mode(MODE_CONTINUOUS_100HZ_16BIT))
    return MAG_INIT_FAILED;
  uint8_t mode;
  if (!read_regs(CNTL1, &mode, 1) || mode != MODE_CONTINUOUS_100HZ_16BIT) return MAG_INIT_FAILED;
  for (uint8_t i = 0; i < 3; i++) asa_[i] = asa[i];
  mode_ = mode;
  return MAG_INIT_OK;
}

MagReadResult Ak8963::read(int16_t mag[3], uint8_t *flags) {
  uint8_t st1;
  if (!read_regs(ST1, &st1, 1)) return MAG_BUS_ERROR;
  if (!(st1 & ST1_DRDY)) return MAG_NOT_READY;
  uint8_t raw[7];  // HXL, HXH, HYL, HYH, HZL, HZH, ST2 -- reading ST2 releases the sample
  if (!read_regs(HXL, raw, 7)) return MAG_BUS_ERROR;
  for (uint8_t i = 0; i < 3; i++) mag[i] = (int16_t)((uint16_t)raw[2 * i + 1] << 8 | raw[2 * i]);
  *flags = (uint8_t)((st1 & ST1_DOR ? PROTO_MAG_OVERRUN : 0) |
                     (raw[6] & ST2_HOFL ? PROTO_MAG_OVERFLOW : 0));
  return MAG_READ;
}
