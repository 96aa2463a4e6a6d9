// The firmware's behaviour: bring the sensors up, stream one SAMPLE per MPU-9250 data-ready,
// answer host commands, and supervise the bus (count errors, report them, re-initialise a
// sensor that stops answering) without ever blocking for long.
#ifndef IMU_BRIDGE_IMU_BRIDGE_APP_H
#define IMU_BRIDGE_IMU_BRIDGE_APP_H

#include <avr/pgmspace.h>
#include <stdint.h>

#include "ak8963.h"
#include "host_link.h"
#include "i2c_bus.h"
#include "mpu9250.h"
#include "protocol.h"

class ImuBridgeApp {
 public:
  ImuBridgeApp() : mpu_(bus_), mag_(bus_) {}

  void begin();  // from setup(): about 170 ms with both sensors answering
  void run();    // from loop(): returns quickly; never waits for the sensor

 private:
  // Bring-up and recovery.
  MpuInitResult init_sensors();
  void try_restart_mpu();
  void try_restart_mag();
  MagInitResult start_mag();
  void mpu_lost(PGM_P reason);
  void mag_lost(PGM_P reason);
  void on_mpu_bus_error();
  bool int_pin_follows_data_ready();
  void use_int_pin(bool use);
  void report_init(MpuInitResult result, bool restart);
  void report_mag_init(MagInitResult result);
  void report_counters(uint32_t now_ms);

  // Streaming.
  bool poll_data_ready(MotionReading *m, uint32_t *time_us);
  void publish(const MotionReading &m, uint32_t time_us);
  void read_mag(proto_sample_t *s);
  void supervise_mpu(uint32_t now_ms);
  uint32_t period_us() const { return 1000ul * (1u + config_.smplrt_div); }
  uint16_t stall_ms() const { return (uint16_t)(3u * (1u + config_.smplrt_div) + 50u); }

  // Host commands.
  void service_host();
  void apply_command(const proto_command_t &cmd);
  void change_config(const ImuConfig &config);
  void send_info();
  void warn_bad_command(proto_rx_status_t status, proto_error_t error, uint8_t bad_type);
  void send_text(uint8_t severity, const TextMessage &message) {
    host_.send_text(severity, message);
  }

  I2cBus bus_;
  Mpu9250 mpu_;
  Ak8963 mag_;
  HostLink host_;
  ImuConfig config_ = {4, 0, 0, 3};  // 200 Hz, 250 deg/s, 2 g, DLPF 41 Hz

  bool mpu_ok_ = false;
  bool int_pin_ = false;       // data-ready from the INT pin (else INT_STATUS polling)
  uint8_t mpu_fails_ = 0;      // consecutive failed MPU transactions
  uint16_t mpu_attempts_ = 0;  // failed bring-up attempts since the MPU was lost
  PGM_P restart_reason_ = nullptr;
  uint8_t spurious_ = 0;       // consecutive INT edges without data-ready
  uint8_t edges_seen_ = 0;     // INT edges (counted by the interrupt) already used
  uint32_t last_poll_us_ = 0;  // when INT_STATUS was last polled
  uint32_t last_stamp_us_ = 0;  // time_us of the last sample published
  bool stamp_valid_ = false;    // ... and whether later gaps count as lost samples
  uint32_t mpu_attempt_ms_ = 0;
  uint32_t last_sample_ms_ = 0;
  uint32_t config_check_ms_ = 0;

  bool mag_ok_ = false;
  bool mag_fresh_ = false;     // no reading since (re)initialisation
  MagInitResult mag_init_ = MAG_INIT_NO_ANSWER;
  uint8_t mag_fails_ = 0;
  uint16_t mag_attempts_ = 0;
  uint32_t mag_attempt_ms_ = 0;
  uint32_t mag_read_us_ = 0;
  uint32_t mag_data_ms_ = 0;
  int16_t mag_last_[3] = {0, 0, 0};

  uint32_t reported_i2c_errors_ = 0;
  uint32_t reported_dropped_ = 0;
  uint32_t reported_skipped_ = 0;
  uint32_t report_ms_ = 0;
};

#endif  // IMU_BRIDGE_IMU_BRIDGE_APP_H
