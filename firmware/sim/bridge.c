/*
 * simavr bridge for the roboeye firmware.
 *
 *   bridge ELF [--pulses FILE] [--pca9685 FILE] [--soft-start FILE]
 *
 * Runs the ELF on a simulated ATmega328P, connects UART0 to a new pseudo-terminal and
 * prints the terminal's path as the first line on stdout (nothing else goes to stdout).
 * With --pulses, appends one CSV line per servo pulse: sim_time_us,arduino_pin,width_us
 * (time of the rising edge since reset, width rounded to the microsecond).
 * With --pca9685, a PCA9685 PWM board answers at I2C address 0x40 and every change of its
 * channels 0..5 appends sim_time_us,channel,width_us (0 when the channel is off).
 * With --soft-start, every edge of pin 12 (the Braccio shield's soft start) appends
 * sim_time_us,level.
 * Runs until killed (SIGTERM/SIGINT end it at once with _exit).
 *
 * The pty is served from the simulation thread (no extra thread, no fixed /tmp symlink, so
 * several bridges can run in parallel). Simulated time is paced to wall time while the
 * firmware sleeps; it may still fall behind wall time on a loaded machine.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <math.h>
#include <unistd.h>

#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

/* Arduino Uno pins of the Braccio servos: base 11, shoulder 10, elbow 9, wrist pitch 6,
 * wrist roll 5, gripper 3. */
static const struct {
	char port;
	int bit;
	int arduino_pin;
} servo_pins[] = {{'B', 3, 11}, {'B', 2, 10}, {'B', 1, 9}, {'D', 6, 6}, {'D', 5, 5}, {'D', 3, 3}};
#define N_SERVO_PINS (sizeof(servo_pins) / sizeof(servo_pins[0]))

static avr_t *avr;
static int pty_master = -1;
static FILE *pulses;
static avr_irq_t *uart_input;
static int uart_xon = 1;
static uint8_t rx_buf[512];
static size_t rx_len, rx_done;
static uint8_t tx_buf[512];
static size_t tx_len;
static struct timespec wall_start;

struct pin_state {
	int level;
	avr_cycle_count_t rise;
};
static struct pin_state pin_states[N_SERVO_PINS];

static void on_signal(int sig) {
	(void)sig;
	_exit(0); /* uart and simavr teardown can hang; nothing needs flushing */
}

static void logger(avr_t *a, const int level, const char *fmt, va_list ap) {
	(void)a;
	if (level <= LOG_WARNING) vfprintf(stderr, fmt, ap);
}

static uint64_t wall_us(void) {
	struct timespec now;
	clock_gettime(CLOCK_MONOTONIC, &now);
	return (uint64_t)(now.tv_sec - wall_start.tv_sec) * 1000000u + (uint64_t)((now.tv_nsec - wall_start.tv_nsec) / 1000);
}

static uint64_t sim_us(void) { return avr->cycle * 1000000u / avr->frequency; }

/* ---------------------------------------------------------------------------------- UART */
static void flush_tx(void) {
	size_t done = 0;
	while (done < tx_len) {
		ssize_t n = write(pty_master, tx_buf + done, tx_len - done);
		if (n <= 0) break; /* nobody reading and the pty is full: drop, like a real line */
		done += (size_t)n;
	}
	tx_len = 0;
}

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	tx_buf[tx_len++] = (uint8_t)value;
	if (tx_len == sizeof(tx_buf)) flush_tx();
}

static void uart_xon_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)value;
	(void)param;
	uart_xon = 1;
}

static void uart_xoff_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)value;
	(void)param;
	uart_xon = 0;
}

/* Moves host bytes into the UART while it has room. */
static void pump_pty(void) {
	if (tx_len) flush_tx();
	if (rx_done == rx_len) {
		ssize_t n = read(pty_master, rx_buf, sizeof(rx_buf));
		if (n <= 0) return;
		rx_len = (size_t)n;
		rx_done = 0;
	}
	while (uart_xon && rx_done < rx_len) avr_raise_irq(uart_input, rx_buf[rx_done++]);
}

/* Called when the firmware sleeps: wait (for host bytes at most) until wall time has caught
 * up with simulated time. */
static void sleep_hook(avr_t *a, avr_cycle_count_t how_long) {
	(void)a;
	(void)how_long;
	uint64_t sim = sim_us(), wall = wall_us();
	if (sim > wall && rx_done == rx_len) {
		uint64_t ahead = sim - wall;
		struct pollfd pfd = {.fd = pty_master, .events = POLLIN};
		struct timespec t = {.tv_sec = (time_t)(ahead / 1000000u), .tv_nsec = (long)(ahead % 1000000u) * 1000};
		if (tx_len) flush_tx();
		ppoll(&pfd, 1, &t, NULL);
	}
	pump_pty();
}

/* ------------------------------------------------------------------------------ pulses */
static void pin_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	size_t i = (size_t)param;
	int level = value ? 1 : 0;
	if (level == pin_states[i].level) return;
	pin_states[i].level = level;
	if (level) {
		pin_states[i].rise = avr->cycle;
	} else if (pin_states[i].rise) {
		avr_cycle_count_t width = avr->cycle - pin_states[i].rise;
		fprintf(pulses, "%llu,%d,%llu\n", (unsigned long long)(pin_states[i].rise * 1000000u / avr->frequency),
				servo_pins[i].arduino_pin,
				(unsigned long long)((width * 1000000u + avr->frequency / 2) / avr->frequency));
		fflush(pulses);
	}
}

/* --------------------------------------------------------------------------- PCA9685 */
#define PCA_ADDRESS 0x40
#define PCA_MODE1 0x00
#define PCA_LED0 0x06
#define PCA_PRESCALE 0xFE
#define PCA_CHANNELS 6
static FILE *pca_log;
static avr_irq_t *pca_irq;
static uint8_t pca_regs[256];
static int pca_selected, pca_index;
static uint8_t pca_reg;
static long pca_width[PCA_CHANNELS];

/* Output width of a channel in microseconds from its ON/OFF counts and the prescaler
 * (25 MHz oscillator, 4096 counts per period); 0 when off or sleeping. */
static long pca_channel_us(int ch) {
	const uint8_t *r = pca_regs + PCA_LED0 + 4 * ch;
	if ((pca_regs[PCA_MODE1] & 0x10) || (r[3] & 0x10)) return 0; /* sleep / full off */
	unsigned on = r[0] | (r[1] & 0x0F) << 8, off = r[2] | (r[3] & 0x0F) << 8;
	double period_us = (pca_regs[PCA_PRESCALE] + 1) * 4096.0 / 25.0;
	return lround(((off - on) & 0x0FFF) * period_us / 4096.0);
}

static void pca_log_changes(void) {
	for (int ch = 0; ch < PCA_CHANNELS; ++ch) {
		long w = pca_channel_us(ch);
		if (w == pca_width[ch]) continue;
		pca_width[ch] = w;
		fprintf(pca_log, "%llu,%d,%ld\n", (unsigned long long)sim_us(), ch, w);
		fflush(pca_log);
	}
}

static void pca_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	avr_twi_msg_irq_t v;
	v.u.v = value;
	if (v.u.twi.msg & TWI_COND_STOP) {
		if (pca_selected) pca_log_changes();
		pca_selected = 0;
	}
	if (v.u.twi.msg & TWI_COND_START) {
		pca_selected = (v.u.twi.addr >> 1) == PCA_ADDRESS && !(v.u.twi.addr & 1);
		pca_index = 0;
		if (pca_selected) avr_raise_irq(pca_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
	}
	if (pca_selected && (v.u.twi.msg & TWI_COND_WRITE)) {
		avr_raise_irq(pca_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
		if (pca_index++ == 0) {
			pca_reg = v.u.twi.data;
		} else {
			if (pca_reg == PCA_MODE1) v.u.twi.data &= (uint8_t)~0x80; /* RESTART reads back 0 */
			pca_regs[pca_reg] = v.u.twi.data;
			if (pca_regs[PCA_MODE1] & 0x20) ++pca_reg; /* auto-increment */
		}
	}
}

static void pca_attach(void) {
	static const char *names[2] = {"8>pca9685.out", "32<pca9685.in"};
	pca_irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
	avr_irq_register_notify(pca_irq + TWI_IRQ_OUTPUT, pca_hook, NULL);
	avr_connect_irq(pca_irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), pca_irq + TWI_IRQ_OUTPUT);
	pca_regs[PCA_MODE1] = 0x11; /* power-on: sleeping, ALLCALL */
	pca_regs[PCA_PRESCALE] = 0x1E;
	for (int ch = 0; ch < PCA_CHANNELS; ++ch) pca_regs[PCA_LED0 + 4 * ch + 3] = 0x10;
}

/* ------------------------------------------------------------------- soft start pin */
static FILE *soft_log;
static int soft_level = -1;

static void soft_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	int level = value ? 1 : 0;
	if (level == soft_level) return;
	soft_level = level;
	fprintf(soft_log, "%llu,%d\n", (unsigned long long)sim_us(), level);
	fflush(soft_log);
}

static int usage(void) {
	fprintf(stderr, "usage: bridge ELF [--pulses FILE] [--pca9685 FILE] [--soft-start FILE]\n");
	return 2;
}

int main(int argc, char **argv) {
	const char *elf = NULL, *pulses_path = NULL, *pca_path = NULL, *soft_path = NULL;
	for (int i = 1; i < argc; ++i) {
		if (!strcmp(argv[i], "--pulses") && i + 1 < argc) pulses_path = argv[++i];
		else if (!strcmp(argv[i], "--pca9685") && i + 1 < argc) pca_path = argv[++i];
		else if (!strcmp(argv[i], "--soft-start") && i + 1 < argc) soft_path = argv[++i];
		else if (argv[i][0] == '-' || elf) return usage();
		else elf = argv[i];
	}
	if (!elf) return usage();

	signal(SIGTERM, on_signal);
	signal(SIGINT, on_signal);
	signal(SIGHUP, on_signal);
	signal(SIGPIPE, SIG_IGN);
	avr_global_logger_set(logger);

	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(elf, &fw) != 0) {
		fprintf(stderr, "bridge: cannot read firmware %s\n", elf);
		return 1;
	}
	if (!fw.mmcu[0]) strcpy(fw.mmcu, "atmega328p");
	if (!fw.frequency) fw.frequency = 16000000;
	avr = avr_make_mcu_by_name(fw.mmcu);
	if (!avr) {
		fprintf(stderr, "bridge: unknown MCU %s\n", fw.mmcu);
		return 1;
	}
	avr_init(avr);
	avr_load_firmware(avr, &fw);
	avr->sleep = sleep_hook;
	/* simavr polls a low INT0/INT1 pin every cycle ("strict" level trigger) even with the
	 * interrupt disabled; pin 3 (INT1) is a servo output, low between pulses, which would
	 * slow the simulation about fivefold. The firmware uses no external interrupt. */
	avr_extint_set_strict_lvl_trig(avr, 0, 0);
	avr_extint_set_strict_lvl_trig(avr, 1, 0);

	if (pulses_path) {
		pulses = fopen(pulses_path, "a");
		if (!pulses) {
			fprintf(stderr, "bridge: cannot open %s: %s\n", pulses_path, strerror(errno));
			return 1;
		}
		for (size_t i = 0; i < N_SERVO_PINS; ++i) {
			avr_irq_t *irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(servo_pins[i].port), servo_pins[i].bit);
			avr_irq_register_notify(irq, pin_hook, (void *)i);
		}
	}

	if (soft_path) {
		soft_log = fopen(soft_path, "a");
		if (!soft_log) {
			fprintf(stderr, "bridge: cannot open %s: %s\n", soft_path, strerror(errno));
			return 1;
		}
		avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 4), soft_hook, NULL);
	}
	if (pca_path) {
		pca_log = fopen(pca_path, "a");
		if (!pca_log) {
			fprintf(stderr, "bridge: cannot open %s: %s\n", pca_path, strerror(errno));
			return 1;
		}
		pca_attach();
	}

	/* The pty: raw on both sides; the slave stays open here so that bytes sent before the
	 * host opens it (the boot banner) wait in the terminal and a host close is not a hangup. */
	int slave;
	char slave_name[128];
	if (openpty(&pty_master, &slave, slave_name, NULL, NULL) < 0) {
		fprintf(stderr, "bridge: openpty: %s\n", strerror(errno));
		return 1;
	}
	struct termios tio;
	tcgetattr(slave, &tio);
	cfmakeraw(&tio);
	tcsetattr(slave, TCSANOW, &tio);
	fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);

	uint32_t flags = 0;
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
	flags &= ~AVR_UART_FLAG_STDIO;
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook, NULL);

	printf("%s\n", slave_name);
	fflush(stdout);

	clock_gettime(CLOCK_MONOTONIC, &wall_start);
	for (unsigned iter = 0;; ++iter) {
		int state = avr_run(avr);
		if (state == cpu_Done || state == cpu_Crashed) {
			fprintf(stderr, "bridge: firmware stopped (state %d)\n", state);
			flush_tx();
			return 1;
		}
		if ((iter & 0xFFF) == 0) pump_pty();
	}
}
