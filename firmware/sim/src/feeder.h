/*
 * feeder: the sample schedule of the virtual MPU-9250 and the pipe protocol that fills it.
 *
 * The MPU-9250 produces a sample every configured period of simulated time. For each future
 * sample (up to `lookahead_ns` ahead) the feeder writes a request line on stdout (time, dt,
 * AK8963 measurements due, ranges); the driving process answers with one binary record per
 * request on stdin. When the sample's instant comes, the record goes into the registers and a
 * USE line says so. A register write that changes what the samples would be (rate, ranges,
 * sleep, reset, magnetometer mode) cancels the outstanding requests (CANCEL line) and
 * requests them again, so every sample the firmware reads was computed for its own time and
 * configuration. The protocol is described in ../README.md.
 */
#ifndef FEEDER_H
#define FEEDER_H

#include <stdint.h>
#include <stdio.h>

#include "vsensor.h"

#define FEED_QMAX 256
#define FEED_RECORD_BYTES 26
#define FEED_MIN_PERIOD_NS 1000000u   /* fresh values at most every 1 ms (see README) */

typedef struct feed_slot_t {
	uint32_t idx;
	uint64_t t_ns;
	uint32_t dt_ns;
	uint8_t mag_ticks;
	int have;
	vs_sample_t rec;
} feed_slot_t;

typedef struct feeder_t {
	vsensor_t *vs;
	FILE *out;
	int in_fd;
	uint8_t buf[8192];
	size_t len;

	feed_slot_t q[FEED_QMAX];
	unsigned head, count;
	uint32_t next_idx;
	int active;                   /* the MPU-9250 is awake and sampling */
	uint64_t next_t_ns;           /* instant of the next sample to request */
	uint64_t prev_t_ns;           /* instant of the sample before it */
	uint64_t lookahead_ns;
	int data_timeout_ms;
	int no_data;                  /* constant readings, no requests */
	vs_sample_t fixed;
	int cap_warned;
	uint64_t capped_since_ns;     /* a configured rate above 1 kHz is in effect (0: no) */

	/* Timer hooks: call feeder_consume() at simulated time t_ns. */
	void (*arm)(void *ctx, uint64_t t_ns);
	void (*disarm)(void *ctx);
	uint64_t (*now_ns)(void *ctx);
	void *ctx;

	/* Control requests from the driving process, handled by the main loop. */
	int quit;
	int reset_requested;
	int stats_requested;
	int fatal;                    /* exit code when the feed failed (0: none) */

	uint64_t requests, records, cancelled, discarded, waits, wait_ns_total, wait_ns_max;
} feeder_t;

void feeder_init(feeder_t *f, vsensor_t *vs, FILE *out, int in_fd, uint64_t lookahead_ns,
	int data_timeout_ms);
/* The sensor configuration changed (vsensor hook) or sampling (re)starts: recompute. */
void feeder_config_changed(feeder_t *f);
/* Issue requests up to the lookahead. */
void feeder_topup(feeder_t *f);
/* Read what the driving process sent, waiting up to timeout_ms (0: do not wait). Returns -1
   on end of input. */
int feeder_poll_input(feeder_t *f, int timeout_ms);
/* The head sample's instant has come: put it in the registers (waiting for its record). */
void feeder_consume(feeder_t *f);
/* The AVR was reset (its clock restarts): re-arm the timer for the head sample. */
void feeder_rearm(feeder_t *f);

#endif
