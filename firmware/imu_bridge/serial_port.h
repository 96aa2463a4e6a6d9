// Interrupt-driven USART0 for the ATmega328P at 500000 baud, 8N1.
//
// Used instead of the core's HardwareSerial for speed: HardwareSerial costs about 14 us of CPU
// per byte sent (a virtual call per byte and a heavier transmit interrupt), which is 440 us for
// one 32-byte SAMPLE -- with the 400 us I2C burst that leaves no room at 1 kHz. Here a packet is
// copied into the ring in one loop and the transmit interrupt is a few instructions, about
// 3 us per byte. Nothing in the firmware may use Serial (its interrupt handlers would clash).
#ifndef IMU_BRIDGE_SERIAL_PORT_H
#define IMU_BRIDGE_SERIAL_PORT_H

#include <stdint.h>

namespace serial_port {

const uint32_t BAUD = 500000;  // exact on a 16 MHz AVR with U2X (UBRR 3)
const uint8_t TX_BUFFER_BYTES = 128;  // four SAMPLEs: slack for an INFO or TEXT burst at 1 kHz
const uint8_t RX_BUFFER_BYTES = 32;   // host commands are at most 10 bytes

void begin();
// Bytes that fit in the transmit buffer right now.
uint8_t tx_free();
// Queue n bytes; waits for room when the buffer is full (at 50 bytes per ms, never long).
void write(const uint8_t *data, uint8_t n);
// The next received byte, or -1 when there is none.
int16_t read();
// Received bytes lost because the receive buffer was full, or to a framing/overrun error.
uint16_t rx_errors();

}  // namespace serial_port

#endif  // IMU_BRIDGE_SERIAL_PORT_H
