/*
 * pty_link: one AVR UART bridged to a pseudo-terminal of our own (no /tmp links, no GL).
 *
 * UART output bytes go to the pty master; bytes the host writes to the slave are fed to the
 * UART input while the UART signals room (its XON/XOFF IRQs). Like a USB-serial converter
 * with nobody listening, output is dropped (and counted) while no process has the slave open
 * (on_attach reports the changes). A host flushing its input, as pyserial does when it opens
 * the port, is reported through on_host_flush: the harness resets the AVR then, as DTR does
 * on a Nano.
 */
#ifndef PTY_LINK_H
#define PTY_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "sim_avr.h"

#define PTY_OUT_RING 65536
#define PTY_IN_RING 4096

typedef struct pty_link_t {
	avr_t *avr;
	char uart;
	int master;
	char slave_name[128];
	char link_path[512];          /* optional stable symlink to slave_name ("" for none) */
	int attached;                 /* some process has the slave open */
	int xon;                      /* the UART's input FIFO has room */
	avr_irq_t *uart_input;

	uint8_t out[PTY_OUT_RING];
	size_t out_head, out_len;
	uint8_t in[PTY_IN_RING];
	size_t in_head, in_len;

	void (*on_attach)(void *ctx, int attached);
	void (*on_host_flush)(void *ctx);
	void *ctx;

	uint64_t bytes_to_host;
	uint64_t bytes_from_host;
	uint64_t dropped_detached;    /* UART output while no host had the port open */
	uint64_t dropped_full;        /* UART output while the host did not read (ring full) */
	uint64_t attaches;
} pty_link_t;

/* Creates the pty, connects it to UART `uart` ('0'), clears the UART's stdio echo and
   poll-sleep flags. Returns 0, or -1 with a message on stderr. */
int pty_link_open(pty_link_t *p, avr_t *avr, char uart, const char *link_path);
/* Moves bytes both ways and notices host attach/detach; never blocks. */
void pty_link_service(pty_link_t *p);
/* The fd to wait on for host input, or -1 while detached (the master then polls as hung up). */
int pty_link_wait_fd(const pty_link_t *p);
void pty_link_close(pty_link_t *p);

#endif
