/*
 * vsensor: a register-level virtual MPU-9250 with its AK8963 magnetometer, as an I2C slave.
 *
 * Pure C with no simulator dependency: the harness turns simavr's TWI messages into the four
 * bus primitives below (start, write, read, stop) and hands in samples at the instants the
 * MPU-9250 would produce them. What is modelled, and what not, is listed in ../README.md.
 */
#ifndef VSENSOR_H
#define VSENSOR_H

#include <stdint.h>

/* MPU-9250 registers the model gives meaning to (register map RM-MPU-9250A-00). */
enum {
	MPU_SMPLRT_DIV = 0x19,
	MPU_CONFIG = 0x1A,
	MPU_GYRO_CONFIG = 0x1B,
	MPU_ACCEL_CONFIG = 0x1C,
	MPU_ACCEL_CONFIG2 = 0x1D,
	MPU_INT_PIN_CFG = 0x37,
	MPU_INT_ENABLE = 0x38,
	MPU_INT_STATUS = 0x3A,
	MPU_ACCEL_XOUT_H = 0x3B,
	MPU_TEMP_OUT_H = 0x41,
	MPU_GYRO_XOUT_H = 0x43,
	MPU_GYRO_ZOUT_L = 0x48,
	MPU_USER_CTRL = 0x6A,
	MPU_PWR_MGMT_1 = 0x6B,
	MPU_WHO_AM_I = 0x75,
	MPU_REG_COUNT = 0x80,
};

/* INT_PIN_CFG bits. */
enum {
	MPU_INT_ACTL = 0x80,          /* INT pin active low */
	MPU_INT_LATCH_EN = 0x20,      /* level held until INT_STATUS is cleared; else a 50 us pulse */
	MPU_INT_ANYRD_2CLEAR = 0x10,  /* any register read clears INT_STATUS */
	MPU_INT_BYPASS_EN = 0x02,     /* AK8963 visible on the main bus */
};

enum {
	MPU_PWR_H_RESET = 0x80,
	MPU_PWR_SLEEP = 0x40,
	MPU_USER_I2C_MST_EN = 0x20,
	MPU_RAW_RDY = 0x01,           /* INT_ENABLE / INT_STATUS bit 0 */
};

/* AK8963 registers. */
enum {
	AK_WIA = 0x00,
	AK_INFO = 0x01,
	AK_ST1 = 0x02,
	AK_HXL = 0x03,
	AK_HZH = 0x08,
	AK_ST2 = 0x09,
	AK_CNTL1 = 0x0A,
	AK_CNTL2 = 0x0B,
	AK_ASTC = 0x0C,
	AK_I2CDIS = 0x0F,
	AK_ASAX = 0x10,
	AK_ASAZ = 0x12,
	AK_REG_COUNT = 0x13,
};

enum {
	AK_ST1_DRDY = 0x01,
	AK_ST1_DOR = 0x02,
	AK_ST2_HOFL = 0x08,
	AK_ST2_BITM = 0x10,
	AK_CNTL1_BIT = 0x10,          /* 1: 16-bit output */
	AK_MODE_POWER_DOWN = 0x0,
	AK_MODE_SINGLE = 0x1,
	AK_MODE_CONT1 = 0x2,          /* 8 Hz */
	AK_MODE_CONT2 = 0x6,          /* 100 Hz */
	AK_MODE_EXT_TRIG = 0x4,
	AK_MODE_SELF_TEST = 0x8,
	AK_MODE_FUSE_ROM = 0xF,
};

/* Bits for vsensor_t.nack_mask: make a device stop answering (no ACK to its address). */
enum {
	VS_NACK_MPU = 0x01,
	VS_NACK_AK = 0x02,
};

/* Bits passed to the config-change hook. */
enum {
	VS_CHANGED_SAMPLING = 0x01,   /* rate, sleep, reset, ranges or DLPF of the MPU-9250 */
	VS_CHANGED_MAG = 0x02,        /* AK8963 mode (CNTL1) or soft reset */
};

/* One reading as the sensor registers hold it: counts, MPU-9250 axes for accel/gyro,
   AK8963 axes for the magnetometer (16-bit counts; the model divides by 4 in 14-bit mode). */
typedef struct vs_sample_t {
	int16_t accel[3];
	int16_t temperature;
	int16_t gyro[3];
	int16_t mag[3];
	uint8_t mag_overflow;         /* AK8963 ST2.HOFL for this magnetometer reading */
} vs_sample_t;

typedef struct vs_hooks_t {
	void *ctx;
	/* Called after a register write changed what samples the device produces. */
	void (*config_changed)(void *ctx, unsigned what);
	/* INT pin: asserted (logical, before ACTL), pulse: deassert by itself after 50 us. */
	void (*int_pin)(void *ctx, int asserted, int pulse);
	/* Current simulated time, ns (for the AK8963 measurement schedule). */
	uint64_t (*now_ns)(void *ctx);
} vs_hooks_t;

typedef struct vs_counters_t {
	uint64_t mpu_samples;         /* samples written into the MPU-9250 data registers */
	uint64_t mpu_deferred;        /* of those, held back until a bus transaction ended */
	uint64_t mag_samples;         /* AK8963 measurements completed */
	uint64_t mag_overruns;        /* measurements that set ST1.DOR */
	uint64_t nacks;               /* START conditions not acknowledged */
	uint64_t transactions;        /* START conditions acknowledged */
	uint64_t bad_writes;          /* writes to read-only registers */
} vs_counters_t;

typedef struct vsensor_t {
	uint8_t mpu_addr;             /* 7-bit, 0x68 (AD0 low) */
	uint8_t ak_addr;              /* 7-bit, 0x0C */
	uint8_t who_am_i;             /* 0x71 MPU-9250, 0x73 MPU-9255 */
	uint8_t asa[3];               /* AK8963 fuse ROM ASAX..Z */
	uint8_t nack_mask;            /* VS_NACK_*; set from outside at any time */
	vs_hooks_t hooks;

	uint8_t mpu[MPU_REG_COUNT];
	uint8_t ak[AK_REG_COUNT];

	/* Bus transaction state. */
	int selected;                 /* 0 none, 1 MPU-9250, 2 AK8963 */
	int reading;
	uint32_t bytes_written;       /* in this transaction; the first one is the register pointer */
	uint8_t mpu_ptr;
	uint8_t ak_ptr;

	/* MPU-9250: the user-facing data registers are updated only while the MPU's serial
	   interface is idle, so a burst read always returns one sampling instant (register map,
	   "sensor registers"); data-ready itself is not delayed. */
	int mpu_pending;
	vs_sample_t mpu_pending_sample;

	/* AK8963: once a data register was read, the data is protected until ST2 is read. */
	int ak_protected;
	int ak_pending;
	int16_t ak_pending_mag[3];
	uint8_t ak_pending_hofl;
	uint64_t ak_mode_since_ns;    /* when CNTL1 last changed (anchor of the measurement grid) */

	vs_counters_t counters;
} vsensor_t;

void vsensor_init(vsensor_t *vs, uint8_t who_am_i, const uint8_t asa[3], vs_hooks_t hooks);
/* Power-on state of both chips (MPU-9250 H_RESET values, AK8963 power-down). */
void vsensor_power_on(vsensor_t *vs);

/* Bus primitives; addresses are 7-bit. Each returns 1 for ACK, 0 for NACK. */
int vsensor_start(vsensor_t *vs, uint8_t addr7, int read);
int vsensor_write(vsensor_t *vs, uint8_t byte);
uint8_t vsensor_read(vsensor_t *vs);
void vsensor_stop(vsensor_t *vs);

/* A new MPU-9250 sample at its data-ready instant, with the number of AK8963 measurements
   completed since the previous sample (usually 0 or 1). */
void vsensor_sample(vsensor_t *vs, const vs_sample_t *s, unsigned mag_ticks);

/* What the MPU-9250 is configured to produce. */
int vsensor_sampling(const vsensor_t *vs);               /* awake (not SLEEP) */
uint32_t vsensor_sample_period_ns(const vsensor_t *vs);  /* as configured, before any cap */
uint8_t vsensor_gyro_fs(const vsensor_t *vs);
uint8_t vsensor_accel_fs(const vsensor_t *vs);
uint8_t vsensor_dlpf(const vsensor_t *vs);

/* AK8963 measurement grid: mode (CNTL1 low nibble), its period in ns (0 for none),
   whether output is 16-bit. */
uint8_t vsensor_mag_mode(const vsensor_t *vs);
uint64_t vsensor_mag_period_ns(const vsensor_t *vs);
int vsensor_mag_16bit(const vsensor_t *vs);
/* Number of AK8963 measurements completing in the window (t0, t1] of simulated time. */
unsigned vsensor_mag_ticks(const vsensor_t *vs, uint64_t t0_ns, uint64_t t1_ns);

/* The logical level of the INT line (before ACTL) for a latched configuration. */
int vsensor_int_asserted(const vsensor_t *vs);

#endif
