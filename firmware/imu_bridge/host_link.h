// The serial link to the host (500000 baud, serial_port.h): SAMPLE / INFO / TEXT packets (or the
// report's text lines), one sequence counter for everything sent, and the receiver for host
// commands.
#ifndef IMU_BRIDGE_HOST_LINK_H
#define IMU_BRIDGE_HOST_LINK_H

#include <avr/pgmspace.h>
#include <stdint.h>

#include "protocol.h"

// Builds a TEXT message from flash strings and numbers without String or printf.
class TextMessage {
 public:
  static const uint8_t MAX_CHARS = 80;  // the firmware's own messages are all shorter

  TextMessage &add_P(PGM_P text);
  TextMessage &add_int(int32_t value);
  TextMessage &add_hex(uint8_t value);  // "0x" and two digits

  const char *text() const { return text_; }
  uint8_t length() const { return length_; }

 private:
  char text_[MAX_CHARS];
  uint8_t length_ = 0;
};

class HostLink {
 public:
  void begin();

  bool text_format() const { return text_format_; }
  void set_text_format(bool text) { text_format_ = text; }

  // A SAMPLE, or the report's line in text format. Never blocks: when the serial transmit
  // buffer lacks room the sample is dropped, and in binary format its sequence number is
  // still used up so the host sees the gap. Returns false when dropped.
  bool send_sample(const proto_sample_t &sample);
  // INFO and TEXT go out in binary format only (text format carries sample lines and nothing
  // else); they may wait for room in the transmit buffer (at most about 1 ms).
  void send_info(const proto_info_t &info);
  void send_text(uint8_t severity, const TextMessage &message);

  // Samples that data-ready announced but that could not be read (a bus error, or the sensor
  // busy being re-initialised): their sequence numbers are skipped so the host counts them as
  // lost, as it does for samples dropped on a full link.
  void skip_samples(uint16_t n);

  // Reads received bytes until one frame is complete; PROTO_RX_PENDING when none is.
  proto_rx_status_t poll(proto_command_t *cmd, proto_error_t *err, uint8_t *bad_type);

  uint32_t samples_dropped() const { return samples_dropped_; }
  uint32_t samples_skipped() const { return samples_skipped_; }

 private:
  void write_packet(uint8_t length);

  uint8_t tx_[TextMessage::MAX_CHARS + 8];  // the largest packet sent, COBS and 0x00 included
  proto_rx_t rx_;
  uint16_t seq_ = 0;
  bool text_format_ = false;
  uint32_t samples_dropped_ = 0;
  uint32_t samples_skipped_ = 0;
};

// MAV_SEVERITY values for TEXT.
enum Severity : uint8_t {
  SEVERITY_CRITICAL = 2,
  SEVERITY_ERROR = 3,
  SEVERITY_WARNING = 4,
  SEVERITY_NOTICE = 5,
  SEVERITY_INFO = 6,
};

#endif  // IMU_BRIDGE_HOST_LINK_H
