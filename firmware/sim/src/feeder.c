/*
 * feeder.c: see feeder.h.
 */
#define _GNU_SOURCE
#include "feeder.h"

#include <errno.h>
#include <inttypes.h>
#include <poll.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static uint64_t mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static feed_slot_t *slot_at(feeder_t *f, unsigned k)
{
	return &f->q[(f->head + k) % FEED_QMAX];
}

static uint64_t now(feeder_t *f)
{
	return f->now_ns(f->ctx);
}

void feeder_init(feeder_t *f, vsensor_t *vs, FILE *out, int in_fd, uint64_t lookahead_ns,
	int data_timeout_ms)
{
	memset(f, 0, sizeof(*f));
	f->vs = vs;
	f->out = out;
	f->in_fd = in_fd;
	f->lookahead_ns = lookahead_ns;
	f->data_timeout_ms = data_timeout_ms;
	/* --no-data reading: level and still in MPU axes at the power-on ranges, 25 degC. */
	f->fixed.accel[2] = 16384;
	f->fixed.temperature = 1336;
}

static uint32_t period_ns(feeder_t *f)
{
	uint32_t p = vsensor_sample_period_ns(f->vs);
	return p < FEED_MIN_PERIOD_NS ? FEED_MIN_PERIOD_NS : p;
}

/* Rates above 1 kHz are simulated at 1 kHz. The power-on registers (DLPF_CFG 0: 8 kHz) and a
   passing state between two configuration writes are capped quietly; a firmware that keeps
   such a rate for 50 ms hears about it once. */
static void track_cap(feeder_t *f)
{
	const uint8_t *r = f->vs->mpu;
	int configured = r[MPU_SMPLRT_DIV] || r[MPU_CONFIG] || (r[MPU_GYRO_CONFIG] & 3);
	int capped = configured && vsensor_sample_period_ns(f->vs) < FEED_MIN_PERIOD_NS;
	if (!capped)
		f->capped_since_ns = 0;
	else if (!f->capped_since_ns)
		f->capped_since_ns = now(f) + 1;
}

static void warn_cap(feeder_t *f)
{
	if (f->cap_warned || !f->capped_since_ns || now(f) < f->capped_since_ns + 50000000ull)
		return;
	fprintf(stderr, "imu_sim: sample rate %.0f Hz configured; simulating 1000 Hz "
		"(rates above 1 kHz: DLPF_CFG 0/7 or FCHOICE_B)\n",
		1e9 / vsensor_sample_period_ns(f->vs));
	f->cap_warned = 1;
}

static void cancel_outstanding(feeder_t *f)
{
	if (!f->count)
		return;
	feed_slot_t *first = slot_at(f, 0);
	fprintf(f->out, "CANCEL %" PRIu32 "\n", first->idx);
	/* The next sample keeps its instant; the ones after it follow the new configuration. */
	f->next_t_ns = first->t_ns;
	f->prev_t_ns = first->t_ns - first->dt_ns;
	f->cancelled += f->count;
	f->count = 0;
}

void feeder_config_changed(feeder_t *f)
{
	track_cap(f);
	cancel_outstanding(f);
	if (!vsensor_sampling(f->vs)) {
		f->active = 0;
		if (f->disarm)
			f->disarm(f->ctx);
		return;
	}
	if (!f->active) {
		uint64_t t = now(f);
		f->active = 1;
		f->prev_t_ns = t;
		f->next_t_ns = t + period_ns(f);
	}
	feeder_topup(f);
}

void feeder_topup(feeder_t *f)
{
	if (!f->active)
		return;
	uint64_t horizon = now(f) + f->lookahead_ns;
	while (f->count < FEED_QMAX && (f->count < 2 || f->next_t_ns <= horizon)) {
		feed_slot_t *s = slot_at(f, f->count);
		memset(s, 0, sizeof(*s));
		s->idx = f->next_idx++;
		s->t_ns = f->next_t_ns;
		s->dt_ns = (uint32_t)(f->next_t_ns - f->prev_t_ns);
		s->mag_ticks = (uint8_t)vsensor_mag_ticks(f->vs, f->prev_t_ns, f->next_t_ns);
		if (f->no_data) {
			s->have = 1;
			s->rec = f->fixed;
		} else {
			fprintf(f->out, "REQ %" PRIu32 " %" PRIu64 " %" PRIu32 " %u %u %u %u %u\n",
				s->idx, s->t_ns, s->dt_ns, s->mag_ticks, vsensor_gyro_fs(f->vs),
				vsensor_accel_fs(f->vs), vsensor_dlpf(f->vs), vsensor_mag_16bit(f->vs));
		}
		f->requests++;
		f->count++;
		f->prev_t_ns = f->next_t_ns;
		f->next_t_ns += period_ns(f);
		if (f->count == 1 && f->arm)
			f->arm(f->ctx, s->t_ns);
	}
}

static int16_t rd16(const uint8_t *p)
{
	return (int16_t)(uint16_t)(p[0] | (p[1] << 8));
}

static void take_record(feeder_t *f, const uint8_t *m)
{
	uint32_t idx = (uint32_t)m[1] | ((uint32_t)m[2] << 8) | ((uint32_t)m[3] << 16) |
		((uint32_t)m[4] << 24);
	f->records++;
	if (!f->count || idx < slot_at(f, 0)->idx) {
		f->discarded++;   /* answers a cancelled request */
		return;
	}
	uint32_t k = idx - slot_at(f, 0)->idx;
	if (k >= f->count) {
		fprintf(stderr, "imu_sim: record %" PRIu32 " was never requested; ignored\n", idx);
		f->discarded++;
		return;
	}
	feed_slot_t *s = slot_at(f, k);
	const uint8_t *v = m + 5;
	for (int i = 0; i < 3; i++) {
		s->rec.accel[i] = rd16(v + 2 * i);
		s->rec.gyro[i] = rd16(v + 8 + 2 * i);
		s->rec.mag[i] = rd16(v + 14 + 2 * i);
	}
	s->rec.temperature = rd16(v + 6);
	s->rec.mag_overflow = m[25] & 0x01;
	s->have = 1;
}

/* Parse complete messages in the buffer. Returns -1 on a protocol error. */
static int parse_input(feeder_t *f)
{
	size_t pos = 0;
	while (pos < f->len) {
		const uint8_t *m = f->buf + pos;
		size_t need;
		switch (m[0]) {
		case 'D': need = FEED_RECORD_BYTES; break;
		case 'F': need = 2; break;
		case 'R': case 'S': case 'Q': need = 1; break;
		default:
			fprintf(stderr, "imu_sim: unknown message 0x%02x on stdin; the feed is out of "
				"step, stopping\n", m[0]);
			return -1;
		}
		if (f->len - pos < need)
			break;
		switch (m[0]) {
		case 'D': take_record(f, m); break;
		case 'F':
			f->vs->nack_mask = m[1];
			fprintf(f->out, "FAULT %u\n", m[1]);
			break;
		case 'R': f->reset_requested = 1; break;
		case 'S': f->stats_requested = 1; break;
		case 'Q': f->quit = 1; break;
		}
		pos += need;
	}
	memmove(f->buf, f->buf + pos, f->len - pos);
	f->len -= pos;
	return 0;
}

int feeder_poll_input(feeder_t *f, int timeout_ms)
{
	if (f->in_fd < 0)
		return 0;
	/* Every read follows a poll that reported data, so stdin can stay a blocking descriptor
	   (it may be shared with a terminal when run by hand). */
	for (int wait = timeout_ms;; wait = 0) {
		struct pollfd pfd = {.fd = f->in_fd, .events = POLLIN};
		int r = poll(&pfd, 1, wait);
		if (r < 0 && errno == EINTR)
			continue;
		if (r <= 0)
			return 0;
		ssize_t n = read(f->in_fd, f->buf + f->len, sizeof(f->buf) - f->len);
		if (n == 0 || (n < 0 && errno != EINTR && errno != EAGAIN)) {
			f->in_fd = -1;
			return -1;
		}
		if (n < 0)
			continue;
		f->len += (size_t)n;
		if (parse_input(f) != 0) {
			f->fatal = 2;
			f->quit = 1;
			f->in_fd = -1;
			return -1;
		}
	}
}

void feeder_consume(feeder_t *f)
{
	if (!f->count)
		return;
	feed_slot_t *s = slot_at(f, 0);
	if (!s->have) {
		uint64_t t0 = mono_ns();
		uint64_t deadline = t0 + (uint64_t)f->data_timeout_ms * 1000000ull;
		f->waits++;
		fflush(f->out);
		while (!s->have) {
			uint64_t t = mono_ns();
			if (t >= deadline || f->in_fd < 0) {
				fprintf(stderr, "imu_sim: no record for sample %" PRIu32 " within %d ms%s; "
					"stopping\n", s->idx, f->data_timeout_ms,
					f->in_fd < 0 ? " (stdin closed)" : "");
				f->fatal = 4;
				f->quit = 1;
				return;
			}
			int left_ms = (int)((deadline - t) / 1000000ull) + 1;
			if (feeder_poll_input(f, left_ms) < 0 && f->fatal) {
				f->quit = 1;
				return;
			}
			if (f->quit && !s->have)
				return;
		}
		uint64_t waited = mono_ns() - t0;
		f->wait_ns_total += waited;
		if (waited > f->wait_ns_max)
			f->wait_ns_max = waited;
	}
	feed_slot_t done = *s;
	f->head = (f->head + 1) % FEED_QMAX;
	f->count--;
	vsensor_sample(f->vs, &done.rec, done.mag_ticks);
	warn_cap(f);
	if (!f->no_data)
		fprintf(f->out, "USE %" PRIu32 " %" PRIu64 "\n", done.idx, done.t_ns);
	feeder_topup(f);
	if (f->count && f->arm)
		f->arm(f->ctx, slot_at(f, 0)->t_ns);
}

void feeder_rearm(feeder_t *f)
{
	if (f->count && f->arm)
		f->arm(f->ctx, slot_at(f, 0)->t_ns);
}
