#include "serial_port.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

namespace serial_port {
namespace {

const uint8_t TX_MASK = TX_BUFFER_BYTES - 1;
const uint8_t RX_MASK = RX_BUFFER_BYTES - 1;
static_assert((TX_BUFFER_BYTES & TX_MASK) == 0 && (RX_BUFFER_BYTES & RX_MASK) == 0,
              "ring sizes must be powers of two");

// Shared with the interrupt handlers. Each index has one writer: tx_head and rx_tail the main
// code, tx_tail and rx_head the interrupts; single bytes, so reads and writes are atomic.
uint8_t tx_buffer[TX_BUFFER_BYTES];
volatile uint8_t tx_head;
volatile uint8_t tx_tail;
uint8_t rx_buffer[RX_BUFFER_BYTES];
volatile uint8_t rx_head;
volatile uint8_t rx_tail;
volatile uint16_t rx_error_count;

}  // namespace

void begin() {
  tx_head = tx_tail = rx_head = rx_tail = 0;
  UCSR0A = _BV(U2X0);
  const uint16_t ubrr = (uint16_t)((F_CPU / 8 + BAUD / 2) / BAUD - 1);  // 3 at 16 MHz
  UBRR0H = (uint8_t)(ubrr >> 8);
  UBRR0L = (uint8_t)ubrr;
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8 data bits, no parity, 1 stop bit
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

uint8_t tx_free() { return (uint8_t)((tx_tail - tx_head - 1) & TX_MASK); }

void write(const uint8_t *data, uint8_t n) {
  while (n) {
    uint8_t room = tx_free();
    if (room == 0) continue;  // the transmit interrupt makes room every 20 us
    if (room > n) room = n;
    uint8_t head = tx_head;
    for (uint8_t i = 0; i < room; i++) {
      tx_buffer[head] = *data++;
      head = (head + 1) & TX_MASK;
    }
    tx_head = head;
    n -= room;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { UCSR0B |= _BV(UDRIE0); }
  }
}

int16_t read() {
  uint8_t tail = rx_tail;
  if (tail == rx_head) return -1;
  uint8_t c = rx_buffer[tail];
  rx_tail = (tail + 1) & RX_MASK;
  return c;
}

uint16_t rx_errors() {
  uint16_t n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = rx_error_count; }
  return n;
}

}  // namespace serial_port

ISR(USART_UDRE_vect) {
  using namespace serial_port;
  uint8_t tail = tx_tail;
  UDR0 = tx_buffer[tail];
  tail = (tail + 1) & TX_MASK;
  tx_tail = tail;
  if (tail == tx_head) UCSR0B &= (uint8_t)~_BV(UDRIE0);
}

ISR(USART_RX_vect) {
  using namespace serial_port;
  bool bad = UCSR0A & (_BV(FE0) | _BV(DOR0));  // read before UDR0, which clears them
  uint8_t c = UDR0;
  uint8_t head = rx_head;
  uint8_t next = (head + 1) & RX_MASK;
  if (bad || next == rx_tail) {
    rx_error_count++;
    return;
  }
  rx_buffer[head] = c;
  rx_head = next;
}
