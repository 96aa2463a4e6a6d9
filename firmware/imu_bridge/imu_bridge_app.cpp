#include "imu_bridge_app.h"

#include <Arduino.h>

namespace {
const uint8_t FW_VERSION[3] = {1, 0, 0};
const uint8_t INT_PIN = 2;  // MPU-9250 INT -> D2 (INT0)

const uint16_t RETRY_MS = 500;             // bring-up attempts for a sensor that does not answer
const uint16_t MAG_SLOW_RETRY_MS = 10000;  // ... for the AK8963 after MAG_FAST_RETRIES failures
const uint8_t MAG_FAST_RETRIES = 10;       // (a board without one should not flood the bus)
const uint16_t CONFIG_CHECK_MS = 1000;     // read the settings back to notice a power glitch
const uint16_t REPORT_MS = 2000;           // error counters go out at most this often
const uint16_t MAG_STALL_MS = 250;         // answering but no DRDY for this long: re-initialise
const uint16_t MAG_HOLDOFF_US = 7000;      // no ST1 poll sooner than this after a reading
const uint8_t FAILS_BEFORE_LOST = 3;       // consecutive bus errors: the sensor is lost
const uint8_t SPURIOUS_BEFORE_POLLING = 8;  // INT edges without data-ready: pin not usable
const uint8_t EDGE_WAIT_US = 40;     // how long a high INT pin may wait for its interrupt
const uint16_t POLL_WINDOW_US = 300;  // polls closer than this: data-ready between them
const uint16_t MAX_COUNTED_GAP_PERIODS = 1000;  // longer gaps are outages, not lost samples

// Written by the INT0 interrupt: the time of the latest data-ready edge and a count of edges.
// The only state outside ImuBridgeApp, because an interrupt handler cannot reach an object.
volatile uint32_t isr_edge_us;
volatile uint8_t isr_edges;

void on_data_ready() {
  isr_edge_us = micros();
  isr_edges++;
}

PGM_P i2c_result_name(uint8_t result) {
  switch (result) {
    case I2C_TOO_LONG: return PSTR("data too long");
    case I2C_NACK_ADDRESS: return PSTR("address NACK");
    case I2C_NACK_DATA: return PSTR("data NACK");
    case I2C_TIMEOUT: return PSTR("timeout");
    case I2C_SHORT_READ: return PSTR("short read");
    default: return PSTR("bus error");
  }
}
}  // namespace

// ---- bring-up and recovery -------------------------------------------------------------------

void ImuBridgeApp::begin() {
  host_.begin();
  bus_.begin();
  pinMode(INT_PIN, INPUT);  // the MPU-9250 drives INT push-pull at 3.3 V
  mpu_attempt_ms_ = millis();
  MpuInitResult result = init_sensors();
  send_info();  // the first packet after boot, seq 0
  report_init(result, false);
  if (result != MPU_INIT_OK) mpu_attempts_ = 1;
}

MpuInitResult ImuBridgeApp::init_sensors() {
  use_int_pin(false);
  mpu_ok_ = false;
  mag_ok_ = false;
  MpuInitResult result = mpu_.init(config_);
  if (result != MPU_INIT_OK) {
    mag_.forget();
    return result;
  }
  mpu_ok_ = true;
  mpu_fails_ = 0;
  mag_init_ = start_mag();
  use_int_pin(int_pin_follows_data_ready());
  last_sample_ms_ = config_check_ms_ = millis();
  stamp_valid_ = false;
  return result;
}

MagInitResult ImuBridgeApp::start_mag() {
  mag_attempt_ms_ = millis();
  MagInitResult result = mpu_.enable_bypass() ? mag_.init() : MAG_INIT_NO_ANSWER;
  mag_ok_ = result == MAG_INIT_OK;
  if (mag_ok_) {
    mag_fails_ = 0;
    mag_attempts_ = 0;
    mag_fresh_ = true;
    mag_data_ms_ = millis();
  } else {
    mag_.forget();
    mag_attempts_++;
  }
  return result;
}

void ImuBridgeApp::try_restart_mpu() {
  mpu_attempt_ms_ = millis();
  bus_.recover();  // a slave holding SDA low would make every attempt fail
  MpuInitResult result = init_sensors();
  if (result == MPU_INIT_OK) {
    send_info();
    report_init(result, true);
    mpu_attempts_ = 0;
    return;
  }
  if (mpu_attempts_ == 0) report_init(result, true);  // once per outage, then the counters
  mpu_attempts_++;
}

void ImuBridgeApp::try_restart_mag() {
  MagInitResult result = start_mag();  // about 50 ms when it answers: publish() counts the
                                       // samples missed meanwhile
  if (result == MAG_INIT_OK) {
    send_info();
    send_text(SEVERITY_INFO, TextMessage().add_P(PSTR("AK8963 re-initialised")));
  } else if (result == MAG_INIT_WRONG_ID && mag_attempts_ == 1) {
    report_mag_init(result);
  }
}

void ImuBridgeApp::mpu_lost(PGM_P reason) {
  mpu_ok_ = false;
  mag_ok_ = false;
  use_int_pin(false);
  restart_reason_ = reason;
  mpu_attempts_ = 0;
  mpu_attempt_ms_ = millis() - RETRY_MS;  // first attempt right away
}

void ImuBridgeApp::mag_lost(PGM_P reason) {
  mag_ok_ = false;
  mag_.forget();
  mag_attempts_ = 0;
  mag_attempt_ms_ = millis() - RETRY_MS;
  send_text(SEVERITY_WARNING, TextMessage()
                                  .add_P(PSTR("AK8963 "))
                                  .add_P(reason)
                                  .add_P(PSTR("; magnetometer flagged ERROR, re-initialising")));
  send_info();  // flags bit 0 now clear
}

void ImuBridgeApp::on_mpu_bus_error() {
  if (++mpu_fails_ >= FAILS_BEFORE_LOST) mpu_lost(PSTR("after I2C errors"));
}

void ImuBridgeApp::use_int_pin(bool use) {
  if (use && !int_pin_) {
    noInterrupts();
    attachInterrupt(digitalPinToInterrupt(INT_PIN), on_data_ready, RISING);
    // Setting the edge mode can flag an edge, and one from before belongs to no sample read
    // from now on: clear it. (A real one lost here leaves the pin latched high, which
    // poll_data_ready() also handles.)
    EIFR = _BV(INTF0);
    edges_seen_ = isr_edges;
    interrupts();
  } else if (!use && int_pin_) {
    detachInterrupt(digitalPinToInterrupt(INT_PIN));
  }
  int_pin_ = use;
  spurious_ = 0;
}

// The INT pin is usable when it is high exactly while INT_STATUS reports data-ready (the
// interrupt is latched until INT_STATUS is read). A pin that is not connected, or a simulation
// that models only the registers, fails this and the firmware polls INT_STATUS instead.
bool ImuBridgeApp::int_pin_follows_data_ready() {
  uint8_t agree = 0, unclear = 0;
  const uint32_t start_ms = millis();
  const uint16_t window_ms = (uint16_t)(4u * (1u + config_.smplrt_div) + 20u);
  while (agree < 3 && unclear < 8 && millis() - start_ms < window_ms) {
    bool high_before = digitalRead(INT_PIN) == HIGH;
    uint8_t status;
    if (!mpu_.read_int_status(&status)) return false;
    bool high_after = digitalRead(INT_PIN) == HIGH;
    bool ready = status & mpu9250::INT_RAW_DATA_READY;
    if (!ready && high_before) return false;  // pin high without a latched data-ready
    if (ready) {
      // A sample arriving during the read makes one observation inconclusive, not a failure.
      if (high_before && !high_after)
        agree++;
      else
        unclear++;
    }
  }
  return agree == 3;
}

void ImuBridgeApp::report_init(MpuInitResult result, bool restart) {
  if (result == MPU_INIT_NO_ANSWER) {
    send_text(SEVERITY_ERROR,
              TextMessage().add_P(PSTR("MPU-9250 not answering at 0x68 or 0x69; retrying every "))
                  .add_int(RETRY_MS)
                  .add_P(PSTR(" ms")));
    return;
  }
  if (result == MPU_INIT_FAILED) {
    send_text(SEVERITY_ERROR, TextMessage()
                                  .add_P(PSTR("MPU-9250 at "))
                                  .add_hex(mpu_.address())
                                  .add_P(PSTR(" did not take its settings; retrying every "))
                                  .add_int(RETRY_MS)
                                  .add_P(PSTR(" ms")));
    return;
  }
  if (!mpu_.known_chip())
    send_text(SEVERITY_ERROR, TextMessage()
                                  .add_P(PSTR("unexpected WHO_AM_I "))
                                  .add_hex(mpu_.who_am_i())
                                  .add_P(PSTR(" (expected 0x71 MPU-9250 or 0x73 MPU-9255)")));
  report_mag_init(mag_init_);
  TextMessage banner;
  if (restart && restart_reason_ != nullptr)
    banner.add_P(PSTR("MPU-9250 re-initialised ")).add_P(restart_reason_);
  else
    banner.add_P(PSTR("imu_bridge "))
        .add_int(FW_VERSION[0])
        .add_P(PSTR("."))
        .add_int(FW_VERSION[1])
        .add_P(PSTR("."))
        .add_int(FW_VERSION[2])
        .add_P(PSTR(" MPU at "))
        .add_hex(mpu_.address());
  banner.add_P(int_pin_ ? PSTR("; data-ready: INT pin D2")
                        : PSTR("; data-ready: INT_STATUS polling"));
  send_text(SEVERITY_INFO, banner);
}

void ImuBridgeApp::report_mag_init(MagInitResult result) {
  switch (result) {
    case MAG_INIT_OK: return;
    case MAG_INIT_NO_ANSWER:
      send_text(SEVERITY_WARNING,
                TextMessage().add_P(PSTR("AK8963 not answering at 0x0c; mag flagged ERROR")));
      return;
    case MAG_INIT_WRONG_ID:
      send_text(SEVERITY_ERROR, TextMessage()
                                    .add_P(PSTR("unexpected AK8963 WIA "))
                                    .add_hex(mag_.wia())
                                    .add_P(PSTR(" (expected 0x48); mag flagged ERROR")));
      return;
    default:
      send_text(SEVERITY_WARNING,
                TextMessage().add_P(PSTR("AK8963 did not start; mag flagged ERROR, retrying")));
      return;
  }
}

void ImuBridgeApp::report_counters(uint32_t now_ms) {
  if (now_ms - report_ms_ < REPORT_MS || host_.text_format()) return;
  report_ms_ = now_ms;
  uint32_t errors = bus_.errors();
  if (errors != reported_i2c_errors_) {
    send_text(SEVERITY_WARNING, TextMessage()
                                    .add_P(PSTR("I2C errors: "))
                                    .add_int((int32_t)errors)
                                    .add_P(PSTR(" (+"))
                                    .add_int((int32_t)(errors - reported_i2c_errors_))
                                    .add_P(PSTR("), last "))
                                    .add_P(i2c_result_name(bus_.last_result()))
                                    .add_P(PSTR(" at "))
                                    .add_hex(bus_.last_address())
                                    .add_P(PSTR(" reg "))
                                    .add_hex(bus_.last_reg()));
    reported_i2c_errors_ = errors;
  }
  uint32_t skipped = host_.samples_skipped();
  if (skipped != reported_skipped_) {
    send_text(SEVERITY_WARNING, TextMessage()
                                    .add_P(PSTR("samples skipped (unreadable or sensor busy): "))
                                    .add_int((int32_t)skipped)
                                    .add_P(PSTR(" (+"))
                                    .add_int((int32_t)(skipped - reported_skipped_))
                                    .add_P(PSTR(")")));
    reported_skipped_ = skipped;
  }
  uint32_t dropped = host_.samples_dropped();
  if (dropped != reported_dropped_) {
    send_text(SEVERITY_WARNING, TextMessage()
                                    .add_P(PSTR("serial link full: "))
                                    .add_int((int32_t)dropped)
                                    .add_P(PSTR(" samples dropped (+"))
                                    .add_int((int32_t)(dropped - reported_dropped_))
                                    .add_P(PSTR(")")));
    reported_dropped_ = dropped;
  }
}

// ---- streaming ---------------------------------------------------------------------------------

void ImuBridgeApp::run() {
  service_host();
  uint32_t now_ms = millis();
  if (!mpu_ok_) {
    if (now_ms - mpu_attempt_ms_ >= RETRY_MS) try_restart_mpu();
  } else {
    MotionReading m;
    uint32_t time_us;
    if (poll_data_ready(&m, &time_us))
      publish(m, time_us);
    else if (mpu_ok_)
      supervise_mpu(now_ms);
    uint16_t retry_ms = mag_attempts_ < MAG_FAST_RETRIES ? RETRY_MS : MAG_SLOW_RETRY_MS;
    if (mpu_ok_ && !mag_ok_ && millis() - mag_attempt_ms_ >= retry_ms) try_restart_mag();
  }
  report_counters(millis());
}

bool ImuBridgeApp::poll_data_ready(MotionReading *m, uint32_t *time_us) {
  uint8_t status;
  if (int_pin_) {
    noInterrupts();
    uint8_t edges = isr_edges;
    uint32_t edge_us = isr_edge_us;
    interrupts();
    bool new_edge = edges != edges_seen_;
    uint32_t high_us = 0;  // when the pin was seen high without an edge
    if (!new_edge) {
      if (digitalRead(INT_PIN) == LOW) return false;
      // High without a counted edge: either its interrupt has not run yet, or the pin was
      // latched high already when this sample came (the previous one was read too late).
      high_us = micros();
      while (isr_edges == edges_seen_ && micros() - high_us < EDGE_WAIT_US) {
      }
      noInterrupts();
      edges = isr_edges;
      edge_us = isr_edge_us;
      interrupts();
      new_edge = edges != edges_seen_;
    }
    const uint32_t read_us = micros();
    bool ok = mpu_.read_status_and_motion(&status, m);
    edges_seen_ = edges;
    if (!ok) {
      on_mpu_bus_error();
      return false;
    }
    mpu_fails_ = 0;
    if (!(status & mpu9250::INT_RAW_DATA_READY)) {
      if (++spurious_ >= SPURIOUS_BEFORE_POLLING) {
        use_int_pin(false);
        send_text(SEVERITY_NOTICE,
                  TextMessage().add_P(PSTR("INT pin D2 not following data-ready; "))
                      .add_P(PSTR("polling INT_STATUS")));
      }
      return false;
    }
    spurious_ = 0;
    // An edge older than a period and a half belongs to a sample that was overwritten while
    // the firmware was busy (the pin stayed latched, so later samples raised no edge): the
    // data are newer than any time known for them. Drop them; publish() counts the gap.
    if (new_edge && read_us - edge_us > period_us() + period_us() / 2) return false;
    *time_us = new_edge ? edge_us : high_us;
    return true;
  }
  // Data-ready came after the previous poll read INT_STATUS and before this one did: take the
  // middle when the polls were close (the loop was idle: within about 50 us), else this poll's
  // time (the loop was busy with the previous sample; never earlier than the truth).
  const uint32_t poll_us = micros();
  const uint32_t previous_poll_us = last_poll_us_;
  last_poll_us_ = poll_us;
  if (!mpu_.read_int_status(&status)) {
    on_mpu_bus_error();
    return false;
  }
  mpu_fails_ = 0;
  if (!(status & mpu9250::INT_RAW_DATA_READY)) return false;
  const uint32_t window_us = poll_us - previous_poll_us;
  if (window_us > period_us() + period_us() / 2) return false;  // as in the INT pin case
  *time_us = window_us <= POLL_WINDOW_US ? previous_poll_us + window_us / 2 : poll_us;
  if (!mpu_.read_motion(m)) {
    on_mpu_bus_error();
    return false;
  }
  return true;
}

void ImuBridgeApp::publish(const MotionReading &m, uint32_t time_us) {
  // Samples the MPU-9250 produced but the firmware could not read (busy re-initialising the
  // AK8963, a bus error, a stale data-ready): leave their sequence numbers out, so the host
  // counts them as lost. Outages and setting changes restart the count (stamp_valid_).
  if (stamp_valid_) {
    const uint32_t periods = (time_us - last_stamp_us_ + period_us() / 2) / period_us();
    if (periods > 1 && periods <= MAX_COUNTED_GAP_PERIODS)
      host_.skip_samples((uint16_t)(periods - 1));
  }
  last_stamp_us_ = time_us;
  stamp_valid_ = true;
  proto_sample_t s;
  s.time_us = time_us;
  for (uint8_t i = 0; i < 3; i++) {
    s.accel[i] = m.accel[i];
    s.gyro[i] = m.gyro[i];
  }
  s.temperature = m.temperature;
  read_mag(&s);
  host_.send_sample(s);
  last_sample_ms_ = millis();
}

void ImuBridgeApp::read_mag(proto_sample_t *s) {
  s->mag_status = 0;
  if (mag_ok_ && (mag_fresh_ || micros() - mag_read_us_ >= MAG_HOLDOFF_US)) {
    int16_t values[3];
    uint8_t flags = 0;
    switch (mag_.read(values, &flags)) {
      case MAG_READ:
        s->mag_status = PROTO_MAG_NEW | flags;
        for (uint8_t i = 0; i < 3; i++) mag_last_[i] = values[i];
        mag_read_us_ = micros();
        mag_data_ms_ = millis();
        mag_fresh_ = false;
        mag_fails_ = 0;
        break;
      case MAG_NOT_READY:
        mag_fails_ = 0;
        if (millis() - mag_data_ms_ > MAG_STALL_MS) mag_lost(PSTR("stopped measuring"));
        break;
      default:
        s->mag_status = PROTO_MAG_ERROR;
        if (++mag_fails_ >= FAILS_BEFORE_LOST) mag_lost(PSTR("not answering"));
        break;
    }
  }
  if (!mag_ok_) s->mag_status = PROTO_MAG_ERROR;
  bool error = s->mag_status & PROTO_MAG_ERROR;
  for (uint8_t i = 0; i < 3; i++) s->mag[i] = error ? 0 : mag_last_[i];
}

void ImuBridgeApp::supervise_mpu(uint32_t now_ms) {
  if (now_ms - last_sample_ms_ > stall_ms()) {
    uint8_t status;
    if (int_pin_ && mpu_.read_int_status(&status) && (status & mpu9250::INT_RAW_DATA_READY)) {
      // Data-ready is latched but the pin never rose: it is not connected after all.
      use_int_pin(false);
      last_sample_ms_ = now_ms;
      send_text(SEVERITY_NOTICE,
                TextMessage().add_P(PSTR("INT pin D2 stays low; polling INT_STATUS")));
      return;
    }
    send_text(SEVERITY_WARNING, TextMessage()
                                    .add_P(PSTR("no data-ready for "))
                                    .add_int((int32_t)(now_ms - last_sample_ms_))
                                    .add_P(PSTR(" ms; re-initialising MPU-9250")));
    mpu_lost(PSTR("after a data-ready stall"));
    return;
  }
  if (now_ms - config_check_ms_ >= CONFIG_CHECK_MS) {
    config_check_ms_ = now_ms;
    bool matches = false;
    if (!mpu_.check_config(config_, &matches)) {
      on_mpu_bus_error();
    } else if (!matches) {
      send_text(SEVERITY_WARNING,
                TextMessage().add_P(PSTR("MPU-9250 lost its settings; re-initialising")));
      mpu_lost(PSTR("after losing its settings"));
    }
  }
}

// ---- host commands -----------------------------------------------------------------------------

void ImuBridgeApp::service_host() {
  proto_command_t cmd;
  proto_error_t error = PROTO_OK;
  uint8_t bad_type = 0;
  for (uint8_t i = 0; i < 4; i++) {  // a few frames per pass, so samples keep flowing
    proto_rx_status_t status = host_.poll(&cmd, &error, &bad_type);
    if (status == PROTO_RX_PENDING) return;
    if (status == PROTO_RX_COMMAND)
      apply_command(cmd);
    else
      warn_bad_command(status, error, bad_type);
  }
}

void ImuBridgeApp::apply_command(const proto_command_t &cmd) {
  ImuConfig config = config_;
  switch (cmd.type) {
    case PROTO_CMD_REQUEST_INFO: send_info(); return;
    case PROTO_CMD_SET_FORMAT:
      host_.set_text_format(cmd.text_format);
      if (!cmd.text_format) send_info();
      return;
    case PROTO_CMD_SET_RATE:
      if (!proto_rate_valid(cmd.rate_hz)) {
        send_text(SEVERITY_WARNING, TextMessage()
                                        .add_P(PSTR("SET_RATE "))
                                        .add_int(cmd.rate_hz)
                                        .add_P(PSTR(" Hz out of range 10..1000")));
        return;
      }
      config.smplrt_div = proto_rate_divider(cmd.rate_hz);
      change_config(config);
      return;
    case PROTO_CMD_SET_RANGES:
      if (!proto_ranges_valid(cmd.gyro_fs_code, cmd.accel_fs_code, cmd.dlpf_cfg)) {
        send_text(SEVERITY_WARNING, TextMessage()
                                        .add_P(PSTR("SET_RANGES "))
                                        .add_int(cmd.gyro_fs_code)
                                        .add_P(PSTR(" "))
                                        .add_int(cmd.accel_fs_code)
                                        .add_P(PSTR(" "))
                                        .add_int(cmd.dlpf_cfg)
                                        .add_P(PSTR(" out of range (gyro 0..3, accel 0..3, "
                                                    "dlpf 1..6)")));
        return;
      }
      config.gyro_fs_code = cmd.gyro_fs_code;
      config.accel_fs_code = cmd.accel_fs_code;
      config.dlpf_cfg = cmd.dlpf_cfg;
      change_config(config);
      return;
    default: return;  // proto_parse_command accepts no other type
  }
}

void ImuBridgeApp::change_config(const ImuConfig &config) {
  config_ = config;
  if (mpu_ok_) {
    if (!mpu_.apply_config(config_)) {
      // The sensor is in an unknown state: re-initialise it (which applies config_, then INFO).
      mpu_lost(PSTR("after a failed settings change"));
      return;
    }
    edges_seen_ = isr_edges;  // an edge from before the change must not produce a sample
    last_sample_ms_ = config_check_ms_ = millis();
    stamp_valid_ = false;  // a new period
  }
  send_info();  // every SAMPLE after this uses the new settings
}

void ImuBridgeApp::send_info() {
  proto_info_t info;
  for (uint8_t i = 0; i < 3; i++) {
    info.fw_version[i] = FW_VERSION[i];
    info.asa[i] = mag_.asa()[i];
  }
  info.who_am_i = mpu_.who_am_i();
  info.ak8963_wia = mag_.wia();
  info.gyro_fs_code = config_.gyro_fs_code;
  info.accel_fs_code = config_.accel_fs_code;
  info.dlpf_cfg = config_.dlpf_cfg;
  info.rate_hz = proto_rate_from_divider(config_.smplrt_div);
  info.mag_mode = mag_ok_ ? mag_.mode() : 0;
  info.flags = mag_ok_ ? 0x01 : 0x00;
  host_.send_info(info);
}

void ImuBridgeApp::warn_bad_command(proto_rx_status_t status, proto_error_t error,
                                    uint8_t bad_type) {
  TextMessage message;
  if (status == PROTO_RX_TOO_LONG) {
    message.add_P(PSTR("command frame too long (over 16 bytes)"));
  } else {
    switch (error) {
      case PROTO_ERR_COBS: message.add_P(PSTR("bad command COBS framing")); break;
      case PROTO_ERR_LENGTH: message.add_P(PSTR("bad command length")); break;
      case PROTO_ERR_CRC: message.add_P(PSTR("bad command CRC")); break;
      case PROTO_ERR_TYPE: message.add_P(PSTR("unknown command type ")).add_hex(bad_type); break;
      default: message.add_P(PSTR("bad command value")); break;
    }
  }
  send_text(SEVERITY_WARNING, message);
}
