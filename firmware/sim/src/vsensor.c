/*
 * vsensor.c: register-level MPU-9250 + AK8963 (see vsensor.h and ../README.md).
 */
#include "vsensor.h"

#include <string.h>

#define NS_PER_S 1000000000ull
#define AK_SINGLE_MEASURE_NS 7200000ull   /* AK8963 single measurement time, max 7.2 ms */
#define AK_CONT1_PERIOD_NS 125000000ull   /* 8 Hz */
#define AK_CONT2_PERIOD_NS 10000000ull    /* 100 Hz */

enum { SEL_NONE = 0, SEL_MPU = 1, SEL_AK = 2 };

static uint64_t now_ns(const vsensor_t *vs)
{
	return vs->hooks.now_ns ? vs->hooks.now_ns(vs->hooks.ctx) : 0;
}

static void notify(vsensor_t *vs, unsigned what)
{
	if (vs->hooks.config_changed)
		vs->hooks.config_changed(vs->hooks.ctx, what);
}

static void int_pin(vsensor_t *vs, int asserted, int pulse)
{
	if (vs->hooks.int_pin)
		vs->hooks.int_pin(vs->hooks.ctx, asserted, pulse);
}

int vsensor_int_asserted(const vsensor_t *vs)
{
	return (vs->mpu[MPU_INT_PIN_CFG] & MPU_INT_LATCH_EN) &&
		(vs->mpu[MPU_INT_ENABLE] & MPU_RAW_RDY) &&
		(vs->mpu[MPU_INT_STATUS] & MPU_RAW_RDY);
}

static void mpu_reset_registers(vsensor_t *vs)
{
	memset(vs->mpu, 0, sizeof(vs->mpu));
	vs->mpu[MPU_PWR_MGMT_1] = 0x01;
	vs->mpu[MPU_WHO_AM_I] = vs->who_am_i;
	vs->mpu_pending = 0;
}

static void ak_reset_registers(vsensor_t *vs)
{
	memset(vs->ak, 0, sizeof(vs->ak));
	vs->ak[AK_WIA] = 0x48;
	vs->ak_protected = 0;
	vs->ak_pending = 0;
	vs->ak_mode_since_ns = now_ns(vs);
}

void vsensor_init(vsensor_t *vs, uint8_t who_am_i, const uint8_t asa[3], vs_hooks_t hooks)
{
	memset(vs, 0, sizeof(*vs));
	vs->mpu_addr = 0x68;
	vs->ak_addr = 0x0C;
	vs->who_am_i = who_am_i;
	memcpy(vs->asa, asa, 3);
	vs->hooks = hooks;
	vsensor_power_on(vs);
}

void vsensor_power_on(vsensor_t *vs)
{
	mpu_reset_registers(vs);
	ak_reset_registers(vs);
	vs->selected = SEL_NONE;
	vs->reading = 0;
	vs->bytes_written = 0;
	vs->mpu_ptr = 0;
	vs->ak_ptr = 0;
}

/* ------------------------------------------------------------------ configuration queries */

int vsensor_sampling(const vsensor_t *vs)
{
	return !(vs->mpu[MPU_PWR_MGMT_1] & MPU_PWR_SLEEP);
}

uint32_t vsensor_sample_period_ns(const vsensor_t *vs)
{
	/* Gyro FCHOICE_B != 0 bypasses the DLPF: 32 kHz and SMPLRT_DIV is not used. */
	if (vs->mpu[MPU_GYRO_CONFIG] & 0x03)
		return (uint32_t)(NS_PER_S / 32000);
	uint8_t dlpf = vsensor_dlpf(vs);
	uint64_t internal_hz = (dlpf == 0 || dlpf == 7) ? 8000 : 1000;
	return (uint32_t)(NS_PER_S * (1u + vs->mpu[MPU_SMPLRT_DIV]) / internal_hz);
}

uint8_t vsensor_gyro_fs(const vsensor_t *vs) { return (vs->mpu[MPU_GYRO_CONFIG] >> 3) & 3; }
uint8_t vsensor_accel_fs(const vsensor_t *vs) { return (vs->mpu[MPU_ACCEL_CONFIG] >> 3) & 3; }
uint8_t vsensor_dlpf(const vsensor_t *vs) { return vs->mpu[MPU_CONFIG] & 7; }
uint8_t vsensor_mag_mode(const vsensor_t *vs) { return vs->ak[AK_CNTL1] & 0x0F; }
int vsensor_mag_16bit(const vsensor_t *vs) { return (vs->ak[AK_CNTL1] & AK_CNTL1_BIT) != 0; }

uint64_t vsensor_mag_period_ns(const vsensor_t *vs)
{
	switch (vsensor_mag_mode(vs)) {
	case AK_MODE_CONT1: return AK_CONT1_PERIOD_NS;
	case AK_MODE_CONT2: return AK_CONT2_PERIOD_NS;
	default: return 0;
	}
}

unsigned vsensor_mag_ticks(const vsensor_t *vs, uint64_t t0_ns, uint64_t t1_ns)
{
	uint64_t anchor = vs->ak_mode_since_ns;
	uint8_t mode = vsensor_mag_mode(vs);
	if (t1_ns <= t0_ns)
		return 0;
	if (mode == AK_MODE_SINGLE || mode == AK_MODE_SELF_TEST) {
		uint64_t done = anchor + AK_SINGLE_MEASURE_NS;
		return t0_ns < done && done <= t1_ns;
	}
	uint64_t period = vsensor_mag_period_ns(vs);
	if (!period)
		return 0;
	uint64_t n1 = t1_ns > anchor ? (t1_ns - anchor) / period : 0;
	uint64_t n0 = t0_ns > anchor ? (t0_ns - anchor) / period : 0;
	return (unsigned)(n1 - n0);
}

/* ------------------------------------------------------------------ MPU-9250 registers */

static int mpu_read_only(uint8_t reg)
{
	return (reg >= MPU_INT_STATUS && reg <= 0x60) || reg == 0x72 || reg == 0x73 ||
		reg == MPU_WHO_AM_I;
}

static void mpu_store_data(vsensor_t *vs, const vs_sample_t *s)
{
	const int16_t words[7] = {
		s->accel[0], s->accel[1], s->accel[2], s->temperature,
		s->gyro[0], s->gyro[1], s->gyro[2],
	};
	for (int i = 0; i < 7; i++) {
		uint16_t w = (uint16_t)words[i];
		vs->mpu[MPU_ACCEL_XOUT_H + 2 * i] = (uint8_t)(w >> 8);   /* big-endian */
		vs->mpu[MPU_ACCEL_XOUT_H + 2 * i + 1] = (uint8_t)(w & 0xFF);
	}
}

static void mpu_clear_status(vsensor_t *vs)
{
	int was = vsensor_int_asserted(vs);
	vs->mpu[MPU_INT_STATUS] &= (uint8_t)~MPU_RAW_RDY;
	if (was)
		int_pin(vs, 0, 0);
}

static uint8_t mpu_read(vsensor_t *vs, uint8_t reg)
{
	uint8_t v = reg < MPU_REG_COUNT ? vs->mpu[reg] : 0;
	if (reg == MPU_INT_STATUS || (vs->mpu[MPU_INT_PIN_CFG] & MPU_INT_ANYRD_2CLEAR))
		mpu_clear_status(vs);
	return v;
}

static void mpu_write(vsensor_t *vs, uint8_t reg, uint8_t v)
{
	if (reg >= MPU_REG_COUNT || mpu_read_only(reg)) {
		vs->counters.bad_writes++;
		return;
	}
	uint8_t old = vs->mpu[reg];
	switch (reg) {
	case MPU_PWR_MGMT_1:
		if (v & MPU_PWR_H_RESET) {
			int was = vsensor_int_asserted(vs);
			mpu_reset_registers(vs);   /* the bit clears itself; PWR_MGMT_1 = 0x01 */
			if (was)
				int_pin(vs, 0, 0);
			notify(vs, VS_CHANGED_SAMPLING);
			return;
		}
		vs->mpu[reg] = v;
		if ((old ^ v) & MPU_PWR_SLEEP)
			notify(vs, VS_CHANGED_SAMPLING);
		return;
	case MPU_SMPLRT_DIV:
	case MPU_CONFIG:
	case MPU_GYRO_CONFIG:
	case MPU_ACCEL_CONFIG:
		vs->mpu[reg] = v;
		if (old != v)
			notify(vs, VS_CHANGED_SAMPLING);
		return;
	case MPU_INT_PIN_CFG:
	case MPU_INT_ENABLE:
		vs->mpu[reg] = v;
		if (old != v)
			int_pin(vs, vsensor_int_asserted(vs), 0);   /* new polarity or latch mode */
		return;
	default:
		vs->mpu[reg] = v;
		return;
	}
}

/* ------------------------------------------------------------------ AK8963 registers */

static void ak_store(vsensor_t *vs, const int16_t mag[3], uint8_t hofl)
{
	for (int i = 0; i < 3; i++) {
		int32_t m = mag[i];
		if (!vsensor_mag_16bit(vs))   /* 14-bit output: 0.6 uT/LSB instead of 0.15 */
			m = (m >= 0 ? m + 2 : m - 2) / 4;
		uint16_t w = (uint16_t)(int16_t)m;
		vs->ak[AK_HXL + 2 * i] = (uint8_t)(w & 0xFF);            /* little-endian */
		vs->ak[AK_HXL + 2 * i + 1] = (uint8_t)(w >> 8);
	}
	vs->ak[AK_ST2] = (uint8_t)((vsensor_mag_16bit(vs) ? AK_ST2_BITM : 0) |
		(hofl ? AK_ST2_HOFL : 0));
	vs->ak[AK_ST1] |= AK_ST1_DRDY;
}

static void ak_measure(vsensor_t *vs, const int16_t mag[3], uint8_t hofl)
{
	uint8_t mode = vsensor_mag_mode(vs);
	if (mode == AK_MODE_POWER_DOWN || mode == AK_MODE_FUSE_ROM)
		return;
	vs->counters.mag_samples++;
	if (vs->ak[AK_ST1] & AK_ST1_DRDY) {
		vs->ak[AK_ST1] |= AK_ST1_DOR;   /* the previous measurement was never read */
		vs->counters.mag_overruns++;
	}
	if (vs->ak_protected) {
		/* Data registers are being read: keep the new data until ST2 releases them. */
		vs->ak_pending = 1;
		memcpy(vs->ak_pending_mag, mag, sizeof(vs->ak_pending_mag));
		vs->ak_pending_hofl = hofl;
	} else {
		ak_store(vs, mag, hofl);
	}
	if (mode == AK_MODE_SINGLE || mode == AK_MODE_SELF_TEST) {
		/* A single measurement ends in power-down; the measurement grid has no further
		   ticks, so the sample schedule does not need to be told. */
		vs->ak[AK_CNTL1] &= 0xF0;
		vs->ak_mode_since_ns = now_ns(vs);
	}
}

static uint8_t ak_read(vsensor_t *vs, uint8_t reg)
{
	if (reg >= AK_REG_COUNT)
		return 0;
	if (reg >= AK_ASAX && reg <= AK_ASAZ)
		return vsensor_mag_mode(vs) == AK_MODE_FUSE_ROM ? vs->asa[reg - AK_ASAX] : 0;
	uint8_t v = vs->ak[reg];
	if (reg >= AK_HXL && reg <= AK_HZH) {
		vs->ak_protected = 1;
		vs->ak[AK_ST1] &= (uint8_t)~(AK_ST1_DRDY | AK_ST1_DOR);
	} else if (reg == AK_ST2) {
		vs->ak_protected = 0;
		vs->ak[AK_ST1] &= (uint8_t)~(AK_ST1_DRDY | AK_ST1_DOR);
		if (vs->ak_pending) {
			vs->ak_pending = 0;
			ak_store(vs, vs->ak_pending_mag, vs->ak_pending_hofl);
		}
	}
	return v;
}

static void ak_write(vsensor_t *vs, uint8_t reg, uint8_t v)
{
	switch (reg) {
	case AK_CNTL1: {
		uint8_t old = vs->ak[AK_CNTL1];
		vs->ak[AK_CNTL1] = v & 0x1F;
		if (old != vs->ak[AK_CNTL1]) {
			vs->ak_mode_since_ns = now_ns(vs);
			notify(vs, VS_CHANGED_MAG);
		}
		return;
	}
	case AK_CNTL2:
		if (v & 0x01) {
			ak_reset_registers(vs);   /* soft reset; SRST clears itself */
			notify(vs, VS_CHANGED_MAG);
		}
		return;
	case AK_ASTC:
	case AK_I2CDIS:
		vs->ak[reg] = v;
		return;
	default:
		vs->counters.bad_writes++;
		return;
	}
}

/* ------------------------------------------------------------------ bus primitives */

static int ak_visible(const vsensor_t *vs)
{
	return (vs->mpu[MPU_INT_PIN_CFG] & MPU_INT_BYPASS_EN) &&
		!(vs->mpu[MPU_USER_CTRL] & MPU_USER_I2C_MST_EN);
}

static void release_mpu(vsensor_t *vs)
{
	if (vs->mpu_pending) {
		vs->mpu_pending = 0;
		mpu_store_data(vs, &vs->mpu_pending_sample);
	}
}

int vsensor_start(vsensor_t *vs, uint8_t addr7, int read)
{
	int target = SEL_NONE;
	if (addr7 == vs->mpu_addr && !(vs->nack_mask & VS_NACK_MPU))
		target = SEL_MPU;
	else if (addr7 == vs->ak_addr && ak_visible(vs) && !(vs->nack_mask & VS_NACK_AK))
		target = SEL_AK;
	if (vs->selected == SEL_MPU && target != SEL_MPU)
		release_mpu(vs);   /* a repeated START to someone else ends the MPU's transaction */
	vs->selected = target;
	vs->reading = read;
	vs->bytes_written = 0;
	if (target == SEL_NONE) {
		vs->counters.nacks++;
		return 0;
	}
	vs->counters.transactions++;
	return 1;
}

int vsensor_write(vsensor_t *vs, uint8_t byte)
{
	if (vs->selected == SEL_NONE || vs->reading)
		return 0;
	uint32_t n = vs->bytes_written++;
	if (vs->selected == SEL_MPU) {
		if (n == 0) {
			vs->mpu_ptr = byte;
		} else {
			mpu_write(vs, vs->mpu_ptr, byte);
			vs->mpu_ptr = (uint8_t)((vs->mpu_ptr + 1) & 0x7F);
		}
	} else {
		if (n == 0) {
			vs->ak_ptr = byte;
		} else {
			ak_write(vs, vs->ak_ptr, byte);
			if (vs->ak_ptr != 0xFF)
				vs->ak_ptr++;
		}
	}
	return 1;
}

uint8_t vsensor_read(vsensor_t *vs)
{
	if (vs->selected == SEL_MPU) {
		uint8_t v = mpu_read(vs, vs->mpu_ptr);
		vs->mpu_ptr = (uint8_t)((vs->mpu_ptr + 1) & 0x7F);
		return v;
	}
	if (vs->selected == SEL_AK) {
		uint8_t v = ak_read(vs, vs->ak_ptr);
		if (vs->ak_ptr != 0xFF)
			vs->ak_ptr++;
		return v;
	}
	return 0xFF;   /* nobody drives the bus: the pull-ups read as ones */
}

void vsensor_stop(vsensor_t *vs)
{
	if (vs->selected == SEL_MPU)
		release_mpu(vs);
	vs->selected = SEL_NONE;
	vs->reading = 0;
	vs->bytes_written = 0;
}

void vsensor_sample(vsensor_t *vs, const vs_sample_t *s, unsigned mag_ticks)
{
	/* Data-ready (INT_STATUS, the INT pin) happens at the sampling instant; only the copy
	   into the user-facing data registers waits for the end of a transaction with us. */
	if (vs->selected == SEL_MPU) {
		vs->mpu_pending = 1;
		vs->mpu_pending_sample = *s;
		vs->counters.mpu_deferred++;
	} else {
		mpu_store_data(vs, s);
	}
	vs->mpu[MPU_INT_STATUS] |= MPU_RAW_RDY;
	vs->counters.mpu_samples++;
	if (vs->mpu[MPU_INT_ENABLE] & MPU_RAW_RDY)
		int_pin(vs, 1, !(vs->mpu[MPU_INT_PIN_CFG] & MPU_INT_LATCH_EN));
	for (unsigned i = 0; i < mag_ticks; i++)
		ak_measure(vs, s->mag, s->mag_overflow);
}
