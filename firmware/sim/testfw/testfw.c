/*
 * testfw: a tiny I2C-to-serial bridge for testing the simulation harness (avr-libc only).
 *
 * UART0 at 500000 baud (U2X; receive by interrupt, sleeping while idle), TWI master at
 * 400 kHz (interrupt-driven). After reset it prints
 * "TESTFW 1\n", then answers one command per line (hex numbers, single spaces):
 *
 *   R aa rr n        read n (1..32) bytes from 7-bit address aa, register rr
 *                    -> "OK b0 b1 ...\n" | "NACK A\n" (address) | "NACK D\n" (data) | "ERR\n"
 *   W aa rr v...     write bytes v... (1..16) to register rr   -> "OK\n" | "NACK A\n" | ...
 *   P n              n times: wait for MPU-9250 INT_STATUS bit 0, then burst-read 0x3B..0x48
 *                    -> one "S b0 ... b13\n" per sample, "TIMEOUT\n" after ~50 ms without one
 *   I                level of the INT pin (PD2) -> "INT 0\n" | "INT 1\n"
 *   X n              n (1..255) raw bytes 0x00, 0x01, ... then "\n" (byte transparency)
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <util/delay.h>

#define BAUD_UBRR 3            /* 16 MHz / (8 * (3 + 1)) = 500000 with U2X */
#define TWI_TWBR 12            /* (16 MHz / 400 kHz - 16) / 2 */
#define MPU 0x68

static void uart_init(void)
{
	UCSR0A = _BV(U2X0);   /* before UBRR: simavr computes the baud rate on the UBRRL write */
	UBRR0H = 0;
	UBRR0L = BAUD_UBRR;
	UCSR0B = _BV(RXCIE0) | _BV(RXEN0) | _BV(TXEN0);
	UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
}

static void put(uint8_t c)
{
	while (!(UCSR0A & _BV(UDRE0)))
		;
	UDR0 = c;
}

static void puts_(const char *s)
{
	while (*s)
		put((uint8_t)*s++);
}

static void put_hex(uint8_t v)
{
	static const char digits[] = "0123456789abcdef";
	put((uint8_t)digits[v >> 4]);
	put((uint8_t)digits[v & 15]);
}

/* Received bytes arrive by interrupt; waiting for one sleeps (idle mode), which also lets the
   simulator skip ahead to the next event instead of executing a polling loop. */
static volatile uint8_t rx_ring[64];
static volatile uint8_t rx_head, rx_tail;

ISR(USART_RX_vect)
{
	uint8_t c = UDR0;
	uint8_t next = (uint8_t)((rx_head + 1) & 63);
	if (next != rx_tail) {
		rx_ring[rx_head] = c;
		rx_head = next;
	}
}

static uint8_t get(void)
{
	for (;;) {
		cli();
		if (rx_head != rx_tail)
			break;
		sleep_enable();
		sei();
		sleep_cpu();
		sleep_disable();
	}
	uint8_t c = rx_ring[rx_tail];
	rx_tail = (uint8_t)((rx_tail + 1) & 63);
	sei();
	return c;
}

/* --- TWI, interrupt-driven like Arduino's Wire ----------------------------------------
 * simavr 1.6 keeps TWINT reading 1 after the firmware writes 1 to clear it, so a polled
 * `while (!(TWCR & _BV(TWINT)))` runs ahead of the bus. The TWI interrupt fires only when a
 * bus step really completes: the ISR notes it and disables itself (leaving TWINT set, as on
 * the hardware), and the next step clears TWINT and enables it again. */

static volatile uint8_t twi_done;

ISR(TWI_vect)
{
	twi_done = 1;
	TWCR = _BV(TWEN);
}

static uint8_t twi_step(uint8_t cr)
{
	twi_done = 0;
	TWCR = (uint8_t)(cr | _BV(TWINT) | _BV(TWEN) | _BV(TWIE));
	while (!twi_done)
		;
	return TWSR & 0xF8;
}

static void twi_stop(void)
{
	TWCR = _BV(TWINT) | _BV(TWSTO) | _BV(TWEN);
	while (TWCR & _BV(TWSTO))
		;
}

/* 0 on ACK, 'A' when the address is not acknowledged. */
static char twi_start(uint8_t sla)
{
	uint8_t st = twi_step(_BV(TWSTA));
	if (st != 0x08 && st != 0x10)
		return 'A';
	TWDR = sla;
	st = twi_step(0);
	/* 0x18 SLA+W ACK, 0x40 SLA+R ACK; simavr 1.6 reports an acknowledged SLA+W as 0x28
	   (data ACK) and a refused one as 0x30 (data NACK). Arduino's Wire treats 0x18 and 0x28
	   alike, so real firmware is unaffected. */
	return (st == 0x18 || st == 0x28 || st == 0x40) ? 0 : 'A';
}

static char twi_write(uint8_t b)
{
	TWDR = b;
	return twi_step(0) == 0x28 ? 0 : 'D';
}

static uint8_t twi_read(uint8_t ack)
{
	twi_step(ack ? _BV(TWEA) : 0);
	return TWDR;
}

static char i2c_read(uint8_t addr, uint8_t reg, uint8_t *out, uint8_t n)
{
	char e = twi_start((uint8_t)(addr << 1));
	if (!e)
		e = twi_write(reg);
	if (!e)
		e = twi_start((uint8_t)((addr << 1) | 1));
	if (!e)
		for (uint8_t i = 0; i < n; i++)
			out[i] = twi_read(i + 1 < n);
	twi_stop();
	return e;
}

static char i2c_write(uint8_t addr, uint8_t reg, const uint8_t *v, uint8_t n)
{
	char e = twi_start((uint8_t)(addr << 1));
	if (!e)
		e = twi_write(reg);
	for (uint8_t i = 0; !e && i < n; i++)
		e = twi_write(v[i]);
	twi_stop();
	return e;
}

/* --- command line ---------------------------------------------------------------------- */

static char line[96];

static uint8_t read_line(void)
{
	uint8_t n = 0;
	for (;;) {
		uint8_t c = get();
		if (c == '\n')
			break;
		if (c != '\r' && n < sizeof(line) - 1)
			line[n++] = (char)c;
	}
	line[n] = 0;
	return n;
}

/* Parse up to max hex numbers after the command letter; returns how many. */
static uint8_t parse_hex(uint8_t *out, uint8_t max)
{
	uint8_t count = 0;
	const char *p = line + 1;
	while (*p && count < max) {
		while (*p == ' ')
			p++;
		if (!*p)
			break;
		uint16_t v = 0;
		uint8_t digits = 0;
		for (;; p++) {
			char c = *p;
			uint8_t d;
			if (c >= '0' && c <= '9') d = (uint8_t)(c - '0');
			else if (c >= 'a' && c <= 'f') d = (uint8_t)(c - 'a' + 10);
			else if (c >= 'A' && c <= 'F') d = (uint8_t)(c - 'A' + 10);
			else break;
			v = (uint16_t)(v * 16 + d);
			digits++;
		}
		if (!digits || v > 0xFF)
			return 0xFF;
		out[count++] = (uint8_t)v;
	}
	return count;
}

static void reply_status(char e)
{
	if (e) {
		puts_("NACK ");
		put((uint8_t)e);
		put('\n');
	} else {
		puts_("OK\n");
	}
}

static void cmd_read(void)
{
	uint8_t a[3], buf[32];
	if (parse_hex(a, 3) != 3 || a[2] == 0 || a[2] > sizeof(buf)) {
		puts_("ERR\n");
		return;
	}
	char e = i2c_read(a[0], a[1], buf, a[2]);
	if (e) {
		reply_status(e);
		return;
	}
	puts_("OK");
	for (uint8_t i = 0; i < a[2]; i++) {
		put(' ');
		put_hex(buf[i]);
	}
	put('\n');
}

static void cmd_write(void)
{
	uint8_t a[18];
	uint8_t n = parse_hex(a, sizeof(a));
	if (n == 0xFF || n < 3) {
		puts_("ERR\n");
		return;
	}
	reply_status(i2c_write(a[0], a[1], a + 2, (uint8_t)(n - 2)));
}

static void cmd_poll(void)
{
	uint8_t a[1], buf[14];
	if (parse_hex(a, 1) != 1) {
		puts_("ERR\n");
		return;
	}
	for (uint8_t k = 0; k < a[0]; k++) {
		uint16_t tries = 0;
		for (;;) {
			uint8_t st = 0;
			char e = i2c_read(MPU, 0x3A, &st, 1);
			if (e) {
				reply_status(e);
				return;
			}
			if (st & 1)
				break;
			if (++tries > 500) {
				puts_("TIMEOUT\n");
				return;
			}
			_delay_us(100);
		}
		char e = i2c_read(MPU, 0x3B, buf, sizeof(buf));
		if (e) {
			reply_status(e);
			return;
		}
		put('S');
		for (uint8_t i = 0; i < sizeof(buf); i++) {
			put(' ');
			put_hex(buf[i]);
		}
		put('\n');
	}
}

static void cmd_pattern(void)
{
	uint8_t a[1];
	if (parse_hex(a, 1) != 1 || a[0] == 0) {
		puts_("ERR\n");
		return;
	}
	for (uint8_t i = 0; i < a[0]; i++)
		put(i);
	put('\n');
}

int main(void)
{
	uart_init();
	TWSR = 0;
	TWBR = TWI_TWBR;
	TWCR = _BV(TWEN);
	DDRD &= (uint8_t)~_BV(PD2);
	EICRA = _BV(ISC01) | _BV(ISC00);   /* INT0 rising edge (not enabled): keeps simavr from
	                                      polling a low level every cycle */
	set_sleep_mode(SLEEP_MODE_IDLE);
	sei();
	puts_("TESTFW 1\n");
	for (;;) {
		if (!read_line())
			continue;
		switch (line[0]) {
		case 'R': cmd_read(); break;
		case 'W': cmd_write(); break;
		case 'P': cmd_poll(); break;
		case 'I': puts_(PIND & _BV(PD2) ? "INT 1\n" : "INT 0\n"); break;
		case 'X': cmd_pattern(); break;
		default: puts_("ERR\n"); break;
		}
	}
}
