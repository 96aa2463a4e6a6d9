/*
 * imu_sim: runs an unmodified AVR firmware ELF in simavr against a virtual MPU-9250 + AK8963
 * on the TWI bus, with UART0 on a pseudo-terminal, fed with sensor readings over stdin.
 *
 *   imu_sim [options] FIRMWARE.elf
 *
 * stdout carries protocol lines for the driving process (first "PTY <path>"), stdin the
 * binary sensor records and control messages, stderr diagnostics. See ../README.md.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <inttypes.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_twi.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_time.h"

#include "feeder.h"
#include "pty_link.h"
#include "vsensor.h"

#define NS_PER_S 1000000000ull
#define INT_PULSE_NS 50000ull
#define RESET_SETTLE_NS 3000000ull   /* host quiet this long after a flush: reset (DTR) */
#define HOST_BACKLOG_MAX 4096u       /* unpaced: UART bytes the host may leave unread before
                                        simulated time waits for it (lock-step with the host) */
#define HOST_WAIT_NS 5000000L        /* longest single wait for the host or for real time */

typedef struct options_t {
	const char *elf;
	const char *mcu;
	uint32_t freq_hz;
	char uart;
	const char *link;
	int realtime;
	double duration_s;
	int no_data;
	uint8_t who_am_i;
	uint8_t asa[3];
	char int_port;               /* 0: INT pin not connected */
	int int_bit;
	int reset_on_open;
	double lookahead_ms;
	int data_timeout_ms;
	double max_lag_ms;
	uint8_t fault;
	int verbose;
	int trace_i2c;
} options_t;

typedef struct harness_t {
	options_t opt;
	avr_t *avr;
	vsensor_t vs;
	feeder_t feed;
	pty_link_t pty;
	avr_irq_t *twi_in;
	avr_irq_t *int_irq;
	uint64_t base_ns;            /* simulated time before the last AVR reset */
	uint64_t anchor_mono_ns;     /* CLOCK_MONOTONIC at simulated time 0 (realtime pacing;
	                                moves later at each ANCHOR) */
	int int_level;
	uint64_t reset_due_mono_ns;  /* reset the MCU at this CLOCK_MONOTONIC time (0: no) */
	uint64_t slice_cycles;
	uint64_t resets, lags, slices;
	uint64_t sleeps;             /* paced: times simulated time was ahead and waited */
	uint64_t behind_ns_max;      /* paced: the furthest simulated time fell behind real time */
	uint64_t host_waits;         /* unpaced: times simulated time stood still for the host */
	int host_waiting;            /* unpaced: in such a wait now */
} harness_t;

static volatile sig_atomic_t g_stop;
static volatile sig_atomic_t g_fault = -1;
static int g_log_level = LOG_ERROR;

static void on_signal(int sig)
{
	if (sig == SIGUSR1)
		g_fault = VS_NACK_MPU | VS_NACK_AK;
	else if (sig == SIGUSR2)
		g_fault = 0;
	else
		g_stop = 1;
}

static void logger(avr_t *avr, const int level, const char *format, va_list ap)
{
	(void)avr;
	if (level > g_log_level)
		return;
	fputs("simavr: ", stderr);
	vfprintf(stderr, format, ap);
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
	(void)avr;
	(void)how_long;
}

static uint64_t mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (uint64_t)ts.tv_sec * NS_PER_S + (uint64_t)ts.tv_nsec;
}

static uint64_t cycles_to_ns(uint32_t hz, uint64_t cycles)
{
	return cycles / hz * NS_PER_S + (cycles % hz) * NS_PER_S / hz;
}

static uint64_t ns_to_cycles_ceil(uint32_t hz, uint64_t ns)
{
	return ns / NS_PER_S * hz + ((ns % NS_PER_S) * hz + NS_PER_S - 1) / NS_PER_S;
}

static uint64_t sim_ns(harness_t *h)
{
	return h->base_ns + cycles_to_ns(h->avr->frequency, h->avr->cycle);
}

/* ------------------------------------------------------------------ sensor hooks */

static uint64_t hook_now_ns(void *ctx) { return sim_ns(ctx); }

static int int_level_for(const harness_t *h, int active)
{
	int active_low = (h->vs.mpu[MPU_INT_PIN_CFG] & MPU_INT_ACTL) != 0;
	return active ? !active_low : active_low;
}

static void drive_int_pin(harness_t *h, int active)
{
	if (!h->int_irq)
		return;
	h->int_level = int_level_for(h, active);
	avr_raise_irq(h->int_irq, (uint32_t)h->int_level);
}

static avr_cycle_count_t int_pulse_end(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)avr;
	(void)when;
	drive_int_pin(param, 0);
	return 0;
}

static void hook_int_pin(void *ctx, int asserted, int pulse)
{
	harness_t *h = ctx;
	drive_int_pin(h, asserted);
	if (asserted && pulse)
		avr_cycle_timer_register(h->avr, ns_to_cycles_ceil(h->avr->frequency, INT_PULSE_NS),
			int_pulse_end, h);
	else
		avr_cycle_timer_cancel(h->avr, int_pulse_end, h);
}

static void hook_config_changed(void *ctx, unsigned what)
{
	harness_t *h = ctx;
	(void)what;
	feeder_config_changed(&h->feed);
}

static avr_cycle_count_t sample_due(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)avr;
	(void)when;
	harness_t *h = param;
	feeder_consume(&h->feed);   /* re-arms itself for the next sample */
	return 0;
}

static void feed_arm(void *ctx, uint64_t t_ns)
{
	harness_t *h = ctx;
	uint64_t now = sim_ns(h);
	uint64_t wait = t_ns > now ? ns_to_cycles_ceil(h->avr->frequency, t_ns - now) : 1;
	avr_cycle_timer_register(h->avr, wait ? wait : 1, sample_due, h);
}

static void feed_disarm(void *ctx)
{
	harness_t *h = ctx;
	avr_cycle_timer_cancel(h->avr, sample_due, h);
}

/* A timer every slice, so a sleeping MCU (simavr skips to the next timer) never advances
   simulated time by more than one slice at once: host bytes and pacing stay on time. */
static avr_cycle_count_t slice_tick(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)avr;
	harness_t *h = param;
	return when + h->slice_cycles;
}

/* ------------------------------------------------------------------ TWI slave glue */

static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	harness_t *h = param;
	avr_twi_msg_irq_t v;
	v.u.v = value;
	uint8_t addr = v.u.twi.addr;
	if (v.u.twi.msg & TWI_COND_STOP) {
		if (h->opt.trace_i2c)
			fprintf(stderr, "i2c: stop\n");
		vsensor_stop(&h->vs);
	}
	if (v.u.twi.msg & TWI_COND_START) {
		int ack = vsensor_start(&h->vs, addr >> 1, addr & 1);
		if (h->opt.trace_i2c)
			fprintf(stderr, "i2c: start 0x%02x %s %s\n", addr >> 1, addr & 1 ? "R" : "W",
				ack ? "ACK" : "NACK");
		if (ack)
			avr_raise_irq(h->twi_in, avr_twi_irq_msg(TWI_COND_ACK, addr, 1));
	}
	if (v.u.twi.msg & TWI_COND_WRITE) {
		int ack = vsensor_write(&h->vs, v.u.twi.data);
		if (h->opt.trace_i2c)
			fprintf(stderr, "i2c: write 0x%02x %s\n", v.u.twi.data, ack ? "ACK" : "NACK");
		if (ack)
			avr_raise_irq(h->twi_in, avr_twi_irq_msg(TWI_COND_ACK, addr, 1));
	}
	if ((v.u.twi.msg & TWI_COND_READ) && h->vs.selected) {
		uint8_t data = vsensor_read(&h->vs);
		if (h->opt.trace_i2c)
			fprintf(stderr, "i2c: read 0x%02x\n", data);
		avr_raise_irq(h->twi_in, avr_twi_irq_msg(TWI_COND_READ, addr, data));
	}
}

/* ------------------------------------------------------------------ AVR reset (DTR) */

static void on_attach(void *ctx, int attached)
{
	(void)ctx;
	fprintf(stdout, "HOST %d\n", attached);
}

static void on_host_flush(void *ctx)
{
	/* pyserial flushes the input as the last step of opening a port: take it as the DTR
	   edge. The reset follows a little later (a Nano's bootloader takes much longer), after
	   a further flush would push it back, so nothing the fresh boot sends is flushed. A host
	   that opens the pty without flushing does not reset the MCU. */
	harness_t *h = ctx;
	if (h->opt.reset_on_open)
		h->reset_due_mono_ns = mono_ns() + RESET_SETTLE_NS;
}

static void reset_avr(harness_t *h)
{
	/* simavr restarts the cycle counter and drops every cycle timer: keep our clock going
	   and re-arm. The sensor is a separate chip and keeps its state; a bus transaction the
	   MCU abandoned ends. */
	h->base_ns = sim_ns(h);
	avr_reset(h->avr);
	vsensor_stop(&h->vs);
	h->resets++;
	fprintf(stdout, "RESET %" PRIu64 "\n", h->base_ns);
	feeder_rearm(&h->feed);
	avr_cycle_timer_register(h->avr, h->slice_cycles, slice_tick, h);
	if (h->int_irq) {
		/* The reset dropped a pending pulse end: back to the latched level. The pin IRQ only
		   notifies changes, so toggle it for the reset port to see a high level. */
		int level = int_level_for(h, vsensor_int_asserted(&h->vs));
		if (level) {
			avr_raise_irq(h->int_irq, 0);
			avr_raise_irq(h->int_irq, 1);
		} else if (h->int_level) {
			avr_raise_irq(h->int_irq, 0);
		}
		h->int_level = level;
	}
}

/* ------------------------------------------------------------------ setup and main loop */

static void print_stats(harness_t *h)
{
	vs_counters_t *c = &h->vs.counters;
	fprintf(stdout, "STATS sim_ns=%" PRIu64 " resets=%" PRIu64 " lags=%" PRIu64
		" sleeps=%" PRIu64 " behind_ns_max=%" PRIu64 " host_waits=%" PRIu64
		" requests=%" PRIu64 " records=%" PRIu64 " cancelled=%" PRIu64 " discarded=%" PRIu64
		" waits=%" PRIu64 " wait_ns_max=%" PRIu64 " mpu_samples=%" PRIu64 " mpu_deferred=%" PRIu64
		" mag_samples=%" PRIu64 " mag_overruns=%" PRIu64 " i2c_transactions=%" PRIu64
		" i2c_nacks=%" PRIu64 " bad_writes=%" PRIu64 " bytes_to_host=%" PRIu64
		" bytes_from_host=%" PRIu64 " dropped_detached=%" PRIu64 " dropped_full=%" PRIu64
		" host_attaches=%" PRIu64 "\n",
		sim_ns(h), h->resets, h->lags, h->sleeps, h->behind_ns_max, h->host_waits,
		h->feed.requests, h->feed.records, h->feed.cancelled,
		h->feed.discarded, h->feed.waits, h->feed.wait_ns_max, c->mpu_samples, c->mpu_deferred,
		c->mag_samples, c->mag_overruns, c->transactions, c->nacks, c->bad_writes,
		h->pty.bytes_to_host, h->pty.bytes_from_host, h->pty.dropped_detached,
		h->pty.dropped_full, h->pty.attaches);
}

static void usage(FILE *to)
{
	fputs(
"usage: imu_sim [options] FIRMWARE.elf\n"
"Run an AVR firmware in simavr with a virtual MPU-9250 + AK8963 on TWI and UART0 on a pty.\n"
"\n"
"  --mcu NAME            MCU (atmega328p)\n"
"  --freq HZ             clock (16000000)\n"
"  --link PATH           also make PATH a symlink to the pty slave\n"
"  --fast                do not pace simulated time to real time: run as fast as the\n"
"                        machine, the feeding process and the host allow (lock-step)\n"
"  --duration-s S        stop after S simulated seconds (default: until stdin closes)\n"
"  --no-data             constant level readings; stdin carries control messages only\n"
"  --who-am-i N          MPU WHO_AM_I (0x71; 0x73 for an MPU-9255)\n"
"  --asa X,Y,Z           AK8963 fuse-ROM sensitivity adjustment (128,128,128)\n"
"  --int-pin PB          MCU pin the MPU INT line drives, e.g. D2 (default), or none\n"
"  --reset-on-open       reset the MCU when a host opens the pty and flushes its input\n"
"                        (as pyserial does; DTR resets a Nano)\n"
"  --lookahead-ms MS     request sensor records this far ahead in simulated time (20)\n"
"  --data-timeout-ms MS  give up when a record is this late (10000)\n"
"  --max-lag-ms MS       behind real time by more than this: stop catching up (250)\n"
"  --fault MASK          start with devices not answering: 1 MPU-9250, 2 AK8963, 3 both\n"
"  --trace-i2c           log every bus event to stderr\n"
"  -v, --verbose         more simavr log output (repeat)\n"
"  -h, --help\n", to);
}

static int parse_options(int argc, char **argv, options_t *o)
{
	static const struct option longopts[] = {
		{"mcu", required_argument, 0, 'm'},
		{"freq", required_argument, 0, 'f'},
		{"link", required_argument, 0, 'l'},
		{"fast", no_argument, 0, 'F'},
		{"duration-s", required_argument, 0, 'd'},
		{"no-data", no_argument, 0, 'n'},
		{"who-am-i", required_argument, 0, 'w'},
		{"asa", required_argument, 0, 'a'},
		{"int-pin", required_argument, 0, 'i'},
		{"reset-on-open", no_argument, 0, 'r'},
		{"lookahead-ms", required_argument, 0, 'L'},
		{"data-timeout-ms", required_argument, 0, 't'},
		{"max-lag-ms", required_argument, 0, 'g'},
		{"fault", required_argument, 0, 'x'},
		{"trace-i2c", no_argument, 0, 'T'},
		{"verbose", no_argument, 0, 'v'},
		{"help", no_argument, 0, 'h'},
		{0, 0, 0, 0},
	};
	*o = (options_t){
		.mcu = "atmega328p", .freq_hz = 16000000, .uart = '0', .realtime = 1,
		.who_am_i = 0x71, .asa = {128, 128, 128}, .int_port = 'D', .int_bit = 2,
		.lookahead_ms = 20.0, .data_timeout_ms = 10000, .max_lag_ms = 250.0,
	};
	int c;
	while ((c = getopt_long(argc, argv, "vh", longopts, NULL)) != -1) {
		char *end = NULL;
		switch (c) {
		case 'm': o->mcu = optarg; break;
		case 'f': o->freq_hz = (uint32_t)strtoul(optarg, &end, 0); break;
		case 'l': o->link = optarg; break;
		case 'F': o->realtime = 0; break;
		case 'd': o->duration_s = strtod(optarg, &end); break;
		case 'n': o->no_data = 1; break;
		case 'w': o->who_am_i = (uint8_t)strtoul(optarg, &end, 0); break;
		case 'a': {
			unsigned x, y, z;
			if (sscanf(optarg, "%u,%u,%u", &x, &y, &z) != 3 || x > 255 || y > 255 || z > 255) {
				fprintf(stderr, "imu_sim: --asa expects three bytes X,Y,Z, got %s\n", optarg);
				return -1;
			}
			o->asa[0] = (uint8_t)x, o->asa[1] = (uint8_t)y, o->asa[2] = (uint8_t)z;
			break;
		}
		case 'i':
			if (strcmp(optarg, "none") == 0) {
				o->int_port = 0;
			} else if (strlen(optarg) == 2 && optarg[0] >= 'A' && optarg[0] <= 'L' &&
					optarg[1] >= '0' && optarg[1] <= '7') {
				o->int_port = optarg[0];
				o->int_bit = optarg[1] - '0';
			} else {
				fprintf(stderr, "imu_sim: --int-pin expects a port and bit such as D2, "
					"or none; got %s\n", optarg);
				return -1;
			}
			break;
		case 'r': o->reset_on_open = 1; break;
		case 'L': o->lookahead_ms = strtod(optarg, &end); break;
		case 't': o->data_timeout_ms = (int)strtol(optarg, &end, 0); break;
		case 'g': o->max_lag_ms = strtod(optarg, &end); break;
		case 'x': o->fault = (uint8_t)strtoul(optarg, &end, 0); break;
		case 'T': o->trace_i2c = 1; break;
		case 'v': o->verbose++; break;
		case 'h': usage(stdout); exit(0);
		default: usage(stderr); return -1;
		}
		if (end && *end) {
			fprintf(stderr, "imu_sim: bad number '%s'\n", optarg);
			return -1;
		}
	}
	if (optind != argc - 1) {
		usage(stderr);
		return -1;
	}
	o->elf = argv[optind];
	if (!o->freq_hz || o->duration_s < 0 || o->lookahead_ms < 0 || o->data_timeout_ms <= 0) {
		fprintf(stderr, "imu_sim: --freq, --duration-s, --lookahead-ms and --data-timeout-ms "
			"must be positive\n");
		return -1;
	}
	return 0;
}

static int setup(harness_t *h)
{
	options_t *o = &h->opt;
	if (access(o->elf, R_OK) != 0) {
		fprintf(stderr, "imu_sim: cannot read the firmware %s: %s\n", o->elf, strerror(errno));
		return -1;
	}
	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(o->elf, &fw) != 0) {
		fprintf(stderr, "imu_sim: %s is not a readable AVR ELF file\n", o->elf);
		return -1;
	}
	/* An avr-gcc ELF has no .mmcu section: the MCU and clock come from the options. */
	snprintf(fw.mmcu, sizeof(fw.mmcu), "%s", o->mcu);
	fw.frequency = o->freq_hz;
	h->avr = avr_make_mcu_by_name(fw.mmcu);
	if (!h->avr) {
		fprintf(stderr, "imu_sim: simavr does not know the MCU %s\n", o->mcu);
		return -1;
	}
	avr_init(h->avr);
	h->avr->log = (uint8_t)(g_log_level > 7 ? 7 : g_log_level);
	avr_load_firmware(h->avr, &fw);
	h->avr->frequency = o->freq_hz;
	/* Sleep instructions must not usleep: the main loop paces simulated time itself. */
	h->avr->sleep = no_sleep;

	vs_hooks_t hooks = {
		.ctx = h, .config_changed = hook_config_changed, .int_pin = hook_int_pin,
		.now_ns = hook_now_ns,
	};
	vsensor_init(&h->vs, o->who_am_i, o->asa, hooks);
	h->vs.nack_mask = o->fault;

	h->twi_in = avr_io_getirq(h->avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
	avr_irq_t *twi_out = avr_io_getirq(h->avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT);
	if (!h->twi_in || !twi_out) {
		fprintf(stderr, "imu_sim: the MCU %s has no TWI\n", o->mcu);
		return -1;
	}
	avr_irq_register_notify(twi_out, twi_hook, h);
	if (o->int_port) {
		h->int_irq = avr_io_getirq(h->avr, AVR_IOCTL_IOPORT_GETIRQ(o->int_port), o->int_bit);
		if (!h->int_irq) {
			fprintf(stderr, "imu_sim: the MCU has no port %c\n", o->int_port);
			return -1;
		}
		/* Not driven until the sensor asserts it (an undriven input reads low, like the idle
		   line): simavr polls a low INT0 every cycle while EICRA selects low-level mode,
		   which a firmware that does not use the pin would pay for all the time. */
	}

	if (pty_link_open(&h->pty, h->avr, o->uart, o->link) != 0)
		return -1;
	h->pty.on_attach = on_attach;
	h->pty.on_host_flush = on_host_flush;
	h->pty.ctx = h;

	feeder_init(&h->feed, &h->vs, stdout, STDIN_FILENO,
		(uint64_t)(o->lookahead_ms * 1e6), o->data_timeout_ms);
	h->feed.no_data = o->no_data;
	h->feed.arm = feed_arm;
	h->feed.disarm = feed_disarm;
	h->feed.now_ns = hook_now_ns;
	h->feed.ctx = h;
	h->slice_cycles = ns_to_cycles_ceil(o->freq_hz, 200000);   /* 200 us */
	return 0;
}

static void sleep_until_due(harness_t *h, uint64_t ahead_ns)
{
	/* Wait for real time to catch up, waking early for host bytes or feeder input. */
	struct pollfd fds[2];
	int n = 0;
	if (h->feed.in_fd >= 0)
		fds[n++] = (struct pollfd){.fd = h->feed.in_fd, .events = POLLIN};
	int pfd = pty_link_wait_fd(&h->pty);
	if (pfd >= 0)
		fds[n++] = (struct pollfd){.fd = pfd, .events = POLLIN};
	if (ahead_ns > (uint64_t)HOST_WAIT_NS)
		ahead_ns = (uint64_t)HOST_WAIT_NS;   /* notice a host opening the port within 5 ms */
	struct timespec ts = {.tv_sec = 0, .tv_nsec = (long)ahead_ns};
	ppoll(fds, (nfds_t)n, &ts, NULL);
}

static uint64_t pace(harness_t *h, uint64_t max_lag_ns)
{
	/* Paced: how far simulated time is ahead of real time, 0 when the next slice may run.
	   Checked before every slice, so a wake-up for input never runs one early. More than
	   max_lag_ns behind (a stalled machine), resume from now instead of racing to catch up. */
	if (!h->opt.realtime)
		return 0;
	uint64_t t = sim_ns(h);
	uint64_t wall = mono_ns() - h->anchor_mono_ns;
	if (t > wall + 100000ull)
		return t - wall;
	if (wall > t) {
		if (wall - t > h->behind_ns_max)
			h->behind_ns_max = wall - t;
		if (wall - t > max_lag_ns) {
			h->anchor_mono_ns = mono_ns() - t;
			h->lags++;
			fprintf(stdout, "ANCHOR %" PRIu64 "\n", h->anchor_mono_ns);
		}
	}
	return 0;
}

static int host_backlogged(const harness_t *h)
{
	/* Unpaced, a host that does not keep up holds simulated time back instead of losing
	   output: the run is then the same at any machine speed. Paced runs keep real-time
	   behaviour (a host that does not read loses bytes, as behind a USB-serial converter). */
	return !h->opt.realtime && h->pty.attached && h->pty.out_len > HOST_BACKLOG_MAX;
}

static void wait_for_host(harness_t *h)
{
	/* Until the pty has room, waking early for control messages on stdin. */
	struct pollfd fds[2];
	int n = 0;
	fds[n++] = (struct pollfd){.fd = h->pty.master, .events = POLLOUT};
	if (h->feed.in_fd >= 0)
		fds[n++] = (struct pollfd){.fd = h->feed.in_fd, .events = POLLIN};
	struct timespec ts = {.tv_sec = 0, .tv_nsec = HOST_WAIT_NS};
	ppoll(fds, (nfds_t)n, &ts, NULL);
}

static int run(harness_t *h)
{
	options_t *o = &h->opt;
	const uint64_t slice_cycles = h->slice_cycles;
	const uint64_t max_lag_ns = (uint64_t)(o->max_lag_ms * 1e6);
	const uint64_t duration_ns = (uint64_t)(o->duration_s * 1e9);
	const char *reason = "stopped";
	int code = 0;

	fprintf(stdout, "PTY %s\n", h->pty.slave_name);
	h->anchor_mono_ns = mono_ns();
	fprintf(stdout, "START %" PRIu64 "\n", h->anchor_mono_ns);
	feeder_config_changed(&h->feed);   /* the MPU-9250 samples from power-on */
	avr_cycle_timer_register(h->avr, slice_cycles, slice_tick, h);
	fflush(stdout);

	while (!g_stop) {
		int state = cpu_Running;
		uint64_t ahead_ns = pace(h, max_lag_ns);
		if (host_backlogged(h)) {
			if (!h->host_waiting)
				h->host_waits++;
			h->host_waiting = 1;
			wait_for_host(h);
		} else if (ahead_ns) {
			h->sleeps++;
			sleep_until_due(h, ahead_ns);
		} else {
			uint64_t end = h->avr->cycle + slice_cycles;
			h->host_waiting = 0;
			while (h->avr->cycle < end && !h->feed.quit) {
				state = avr_run(h->avr);
				if (state == cpu_Done || state == cpu_Crashed)
					break;
			}
			h->slices++;
		}
		if (state == cpu_Done || state == cpu_Crashed) {
			fprintf(stderr, "imu_sim: the firmware %s at pc 0x%04x\n",
				state == cpu_Done ? "stopped (sleep with interrupts off)" : "crashed",
				(unsigned)h->avr->pc);
			reason = state == cpu_Done ? "firmware-stopped" : "firmware-crashed";
			code = 3;
			break;
		}
		if (g_fault >= 0) {
			h->vs.nack_mask = (uint8_t)g_fault;
			fprintf(stdout, "FAULT %d\n", (int)g_fault);
			g_fault = -1;
		}
		if (feeder_poll_input(&h->feed, 0) < 0 && !o->no_data && !h->feed.fatal) {
			reason = "stdin-closed";
			break;
		}
		if (h->feed.quit) {
			code = h->feed.fatal;
			reason = code == 2 ? "bad-input" : code == 4 ? "no-data" : "quit";
			break;
		}
		pty_link_service(&h->pty);
		if (h->reset_due_mono_ns && mono_ns() >= h->reset_due_mono_ns) {
			h->reset_due_mono_ns = 0;
			reset_avr(h);
		}
		if (h->feed.reset_requested) {
			h->feed.reset_requested = 0;
			reset_avr(h);
		}
		if (h->feed.stats_requested) {
			h->feed.stats_requested = 0;
			print_stats(h);
		}
		feeder_topup(&h->feed);
		if (fflush(stdout) != 0) {
			reason = "stdout-closed";
			code = 0;
			break;
		}
		if (duration_ns && sim_ns(h) >= duration_ns) {
			reason = "duration";
			break;
		}
	}
	if (g_stop)
		reason = "signal";
	pty_link_service(&h->pty);   /* deliver what the UART sent last */
	print_stats(h);
	fprintf(stdout, "EXIT %d %s\n", code, reason);
	fflush(stdout);
	return code;
}

int main(int argc, char **argv)
{
	static harness_t h;
	if (parse_options(argc, argv, &h.opt) != 0)
		return 1;
	g_log_level = LOG_ERROR + h.opt.verbose;
	avr_global_logger_set(logger);

	struct sigaction sa;
	memset(&sa, 0, sizeof(sa));
	sa.sa_handler = on_signal;
	sigaction(SIGINT, &sa, NULL);
	sigaction(SIGTERM, &sa, NULL);
	sigaction(SIGHUP, &sa, NULL);
	sigaction(SIGUSR1, &sa, NULL);
	sigaction(SIGUSR2, &sa, NULL);
	signal(SIGPIPE, SIG_IGN);
	setvbuf(stdout, NULL, _IOFBF, 1 << 16);

	if (setup(&h) != 0)
		return 1;
	int code = run(&h);
	pty_link_close(&h.pty);
	return code;
}
