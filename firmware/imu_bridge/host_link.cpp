#include "host_link.h"

#include "serial_port.h"

TextMessage &TextMessage::add_P(PGM_P text) {
  char c;
  while (length_ < MAX_CHARS && (c = (char)pgm_read_byte(text++)) != 0) text_[length_++] = c;
  return *this;
}

TextMessage &TextMessage::add_int(int32_t value) {
  char digits[12];
  uint8_t n = proto_put_int(digits, value);
  for (uint8_t i = 0; i < n && length_ < MAX_CHARS; i++) text_[length_++] = digits[i];
  return *this;
}

TextMessage &TextMessage::add_hex(uint8_t value) {
  char digits[4] = {'0', 'x'};
  proto_put_hex8(digits + 2, value);
  for (uint8_t i = 0; i < 4 && length_ < MAX_CHARS; i++) text_[length_++] = digits[i];
  return *this;
}

void HostLink::begin() {
  serial_port::begin();
  proto_rx_init(&rx_);
}

void HostLink::write_packet(uint8_t length) {
  serial_port::write(tx_, length);
  seq_++;
}

bool HostLink::send_sample(const proto_sample_t &sample) {
  if (text_format_) {
    char *line = (char *)tx_;
    uint8_t length = proto_format_text_line(line, sample.accel, sample.gyro, sample.mag);
    if (serial_port::tx_free() < length) {
      samples_dropped_++;
      return false;
    }
    serial_port::write(tx_, length);
    return true;
  }
  if (serial_port::tx_free() < PROTO_SAMPLE_WIRE_BYTES) {
    samples_dropped_++;
    seq_++;
    return false;
  }
  write_packet(proto_build_sample(tx_, seq_, &sample));
  return true;
}

void HostLink::skip_samples(uint16_t n) {
  samples_skipped_ += n;
  if (!text_format_) seq_ += n;
}

void HostLink::send_info(const proto_info_t &info) {
  if (text_format_) return;
  write_packet(proto_build_info(tx_, seq_, &info));
}

void HostLink::send_text(uint8_t severity, const TextMessage &message) {
  if (text_format_) return;
  write_packet(proto_build_text(tx_, seq_, severity, message.text(), message.length(),
                                TextMessage::MAX_CHARS));
}

proto_rx_status_t HostLink::poll(proto_command_t *cmd, proto_error_t *err, uint8_t *bad_type) {
  int16_t c;
  while ((c = serial_port::read()) >= 0) {
    proto_rx_status_t status = proto_rx_feed(&rx_, (uint8_t)c, cmd, err, bad_type);
    if (status != PROTO_RX_PENDING) return status;
  }
  return PROTO_RX_PENDING;
}
