/*
 * simavr bridge for the roboeye firmware (and any Uno sketch on UART0, Servo pins, PCA9685).
 *
 *   bridge ELF [--pulses FILE] [--pca9685 FILE] [--soft-start FILE] [--reset-on-open
 *              [--boot-ms MS]]
 *
 * Runs the ELF on a simulated ATmega328P, connects UART0 to a new pseudo-terminal and
 * prints the terminal's path as the first line on stdout (nothing else goes to stdout).
 * With --pulses, appends one CSV line per servo pulse: sim_time_us,arduino_pin,width_us
 * (time of the rising edge since reset, width rounded to the microsecond).
 * With --pca9685, a PCA9685 register model answers on the I2C bus (address 0x40, all-call,
 * software reset; see below) and every change of one of its 16 outputs appends
 * sim_time_us,channel,width_us,counts (0 when the channel is off; counts of 4096).
 * With --soft-start, every edge of pin 12 (the Braccio shield's soft start) appends
 * sim_time_us,level.
 * With --reset-on-open, the MCU reboots whenever a host opens the pty, as a USB Uno does
 * (DTR), after --boot-ms (default 500) of bootloader during which host bytes are lost.
 * Runs until killed (SIGTERM/SIGINT end it at once with _exit).
 *
 * The pty is served from the simulation thread (no extra thread, no fixed /tmp symlink, so
 * several bridges can run in parallel). Simulated time is paced to wall time; a lag is caught
 * up only to 100 ms (more is forgotten), so it never runs ahead of a host's wall clock by
 * more than that; it may run slower than wall time on a loaded machine.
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

/* Wall time since the pacing origin. The origin moves forward when the simulation has
 * fallen more than MAX_LAG_US behind (see pace). */
static uint64_t wall_us(void) {
	struct timespec now;
	clock_gettime(CLOCK_MONOTONIC, &now);
	return (uint64_t)(now.tv_sec - wall_start.tv_sec) * 1000000u + (uint64_t)((now.tv_nsec - wall_start.tv_nsec) / 1000);
}

static uint64_t sim_us(void) { return avr->cycle * 1000000u / avr->frequency; }

static void shift_wall_origin(uint64_t us) {
	wall_start.tv_sec += (time_t)(us / 1000000u);
	wall_start.tv_nsec += (long)(us % 1000000u) * 1000;
	if (wall_start.tv_nsec >= 1000000000L) {
		wall_start.tv_nsec -= 1000000000L;
		++wall_start.tv_sec;
	}
}

/* ---------------------------------------------------------------------------------- UART */
static int host_present = 1; /* without --reset-on-open the bridge holds the slave open */

static void flush_tx(void) {
	size_t done = 0;
	while (host_present && done < tx_len) {
		ssize_t n = write(pty_master, tx_buf + done, tx_len - done);
		if (n <= 0) break; /* nobody reading and the pty is full: drop, like a real line */
		done += (size_t)n;
	}
	tx_len = 0; /* with no host on the port the bytes are lost, as on a closed USB port */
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

/* Paces simulated time to wall time: when the simulation is ahead it waits (for host bytes
 * at most); when it has fallen behind it catches up at full speed, but never more than
 * MAX_LAG_US: a longer lag (a slow or loaded machine, the bridge descheduled) is forgotten.
 * So over any stretch of wall time W simulated time advances at most W + MAX_LAG_US, and a
 * firmware watchdog fed by a host's wall-clock heartbeats never sees them much further
 * apart than they were sent; the small catch-up keeps a wait that overshoots (the kernel
 * wakes a sleeper late on a busy machine) from slowing the simulation down. Called when
 * the firmware sleeps and every few thousand instructions (a firmware that busy-waits
 * never sleeps). */
#define MAX_LAG_US 100000
static void pace(void) {
	uint64_t sim = sim_us(), wall = wall_us();
	if (wall > sim + MAX_LAG_US) {
		shift_wall_origin(wall - sim - MAX_LAG_US);
	} else if (sim > wall && rx_done == rx_len) {
		uint64_t ahead = sim - wall;
		struct pollfd pfd = {.fd = pty_master, .events = POLLIN};
		struct timespec t = {.tv_sec = (time_t)(ahead / 1000000u), .tv_nsec = (long)(ahead % 1000000u) * 1000};
		if (tx_len) flush_tx();
		ppoll(&pfd, 1, &t, NULL);
	}
	pump_pty();
}

static void sleep_hook(avr_t *a, avr_cycle_count_t how_long) {
	(void)a;
	(void)how_long;
	pace();
}

/* --reset-on-open: a USB Uno reboots when a host opens the port (DTR). The bridge does not
 * hold the slave open; the master polls POLLHUP while no host has it open. When a host
 * opens it, the MCU is held in reset for the bootloader's time (host bytes meanwhile are
 * lost) and then restarts the firmware from address 0. Output while no host has the port
 * open is dropped. */
static int reset_on_open;
static unsigned boot_ms = 500;

static int host_has_port(void) {
	struct pollfd pfd = {.fd = pty_master, .events = 0};
	return !(poll(&pfd, 1, 0) == 1 && (pfd.revents & POLLHUP));
}

static void boot_after_open(void) {
	struct timespec end, now;
	clock_gettime(CLOCK_MONOTONIC, &end);
	end.tv_sec += boot_ms / 1000;
	end.tv_nsec += (long)(boot_ms % 1000) * 1000000L;
	if (end.tv_nsec >= 1000000000L) {
		end.tv_nsec -= 1000000000L;
		++end.tv_sec;
	}
	tx_len = 0;
	for (;;) { /* the bootloader: host bytes are swallowed */
		clock_gettime(CLOCK_MONOTONIC, &now);
		long left_ms = (end.tv_sec - now.tv_sec) * 1000L + (end.tv_nsec - now.tv_nsec) / 1000000L;
		if (left_ms <= 0) break;
		struct pollfd pfd = {.fd = pty_master, .events = POLLIN};
		if (poll(&pfd, 1, (int)left_ms) > 0 && (pfd.revents & POLLIN)) (void)!read(pty_master, rx_buf, sizeof(rx_buf));
	}
	rx_len = rx_done = 0;
	avr_reset(avr);
	uart_xon = 1;
	/* sim time keeps counting across the reset: restart the pacing origin at it */
	clock_gettime(CLOCK_MONOTONIC, &wall_start);
	uint64_t sim = sim_us();
	wall_start.tv_sec -= (time_t)(sim / 1000000u);
	wall_start.tv_nsec -= (long)(sim % 1000000u) * 1000;
	if (wall_start.tv_nsec < 0) {
		wall_start.tv_nsec += 1000000000L;
		--wall_start.tv_sec;
	}
}

static void watch_port(void) {
	int present = host_has_port();
	if (present && !host_present) {
		host_present = 1;
		boot_after_open();
	} else if (!present) {
		host_present = 0;
	}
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
/* A register model of the NXP PCA9685 (datasheet rev. 4): registers 0x00-0x45 (MODE1, MODE2,
 * SUBADR1-3, ALLCALLADR, LED0-15 ON/OFF), ALL_LED 0xFA-0xFD (write-only, read 0), PRE_SCALE
 * 0xFE (written only while SLEEP is 1). The register pointer persists across transactions;
 * with MODE1.AI it advances after every data byte read or written (past 0x45 to 0x00, from
 * 0xFA to 0xFE, then to 0x00), without AI it stays. Reads return the register at the pointer.
 * The device answers at 0x40, at ALLCALLADR while MODE1.ALLCALL is set and at SUBADRn while
 * MODE1.SUBn is set; the general call address 0x00 followed by 0x06 and a STOP is the
 * software reset (every register back to its power-on value). Sleep stops the oscillator:
 * every output is off; entering it with a channel on sets RESTART (reads 1), and those
 * channels stay off after waking until a 1 is written to RESTART (which clears it) or the
 * channel is written again. EXTCLK is sticky. Outputs change at the STOP (MODE2.OCH = 0) or
 * at each acknowledged byte (OCH = 1). The 500 us oscillator start-up is not modelled. */
#define PCA_ADDRESS 0x40
#define PCA_GENERAL_CALL 0x00
#define PCA_SWRST 0x06
#define PCA_MODE1 0x00
#define PCA_MODE2 0x01
#define PCA_SUBADR1 0x02
#define PCA_ALLCALLADR 0x05
#define PCA_LED0 0x06
#define PCA_LAST_LED 0x45
#define PCA_ALL_LED 0xFA
#define PCA_PRESCALE 0xFE
#define PCA_CHANNELS 16
#define PCA_RESTART 0x80
#define PCA_EXTCLK 0x40
#define PCA_AI 0x20
#define PCA_SLEEP 0x10
#define PCA_ALLCALL 0x01
#define PCA_OCH 0x08
#define PCA_FULL 0x10 /* bit 4 of LEDn_ON_H / LEDn_OFF_H */
static FILE *pca_log;
static avr_irq_t *pca_irq;
static uint8_t pca_regs[256];
static uint8_t pca_ptr;        /* the control (pointer) register */
static int pca_selected;       /* 0, or the 8-bit address of the transaction */
static int pca_general_call;   /* addressed by the general call address */
static int pca_swrst_armed;    /* general call then 0x06: reset at the STOP */
static int pca_index;          /* data bytes written in this transaction */
static int pca_halted;         /* channels held off by sleep until RESTART */
static long pca_width[PCA_CHANNELS];
static long pca_counts[PCA_CHANNELS];

static void pca_power_on(void) {
	memset(pca_regs, 0, sizeof(pca_regs));
	pca_regs[PCA_MODE1] = PCA_SLEEP | PCA_ALLCALL;
	pca_regs[PCA_MODE2] = 0x04;
	pca_regs[PCA_SUBADR1] = 0xE2;
	pca_regs[PCA_SUBADR1 + 1] = 0xE4;
	pca_regs[PCA_SUBADR1 + 2] = 0xE8;
	pca_regs[PCA_ALLCALLADR] = 0xE0;
	for (int ch = 0; ch < PCA_CHANNELS; ++ch) pca_regs[PCA_LED0 + 4 * ch + 3] = PCA_FULL;
	pca_regs[PCA_PRESCALE] = 0x1E;
	pca_ptr = 0;
	pca_halted = 0;
}

/* Counts high per period of a channel from its registers: 4096 full on, 0 off. */
static long pca_channel_counts(int ch) {
	const uint8_t *r = pca_regs + PCA_LED0 + 4 * ch;
	if (r[3] & PCA_FULL) return 0; /* full off wins over full on */
	if (r[1] & PCA_FULL) return 4096;
	unsigned on = r[0] | (r[1] & 0x0F) << 8, off = r[2] | (r[3] & 0x0F) << 8;
	return (long)((off - on) & 0x0FFF);
}

static int pca_any_on(void) {
	for (int ch = 0; ch < PCA_CHANNELS; ++ch)
		if (pca_channel_counts(ch)) return 1;
	return 0;
}

/* The output of every channel (width in us from the prescaler and the 25 MHz oscillator, 0
 * when off, sleeping or halted); logs the ones that changed. */
static void pca_update_outputs(void) {
	double period_us = (pca_regs[PCA_PRESCALE] + 1) * 4096.0 / 25.0;
	int dark = (pca_regs[PCA_MODE1] & PCA_SLEEP) || pca_halted;
	for (int ch = 0; ch < PCA_CHANNELS; ++ch) {
		long counts = dark ? 0 : pca_channel_counts(ch);
		long w = lround(counts * period_us / 4096.0);
		if (w == pca_width[ch] && counts == pca_counts[ch]) continue;
		pca_width[ch] = w;
		pca_counts[ch] = counts;
		if (pca_log) {
			fprintf(pca_log, "%llu,%d,%ld,%ld\n", (unsigned long long)sim_us(), ch, w, counts);
			fflush(pca_log);
		}
	}
}

static void pca_write_mode1(uint8_t v) {
	uint8_t old = pca_regs[PCA_MODE1];
	uint8_t next = (uint8_t)((v & ~PCA_RESTART) | (old & PCA_EXTCLK)); /* EXTCLK sticky */
	int restart_bit = old & PCA_RESTART;
	if (!(old & PCA_SLEEP) && (next & PCA_SLEEP) && pca_any_on()) {
		restart_bit = PCA_RESTART; /* put to sleep with channels running */
		pca_halted = 1;
	}
	if ((v & PCA_RESTART) && restart_bit && !(next & PCA_SLEEP)) {
		restart_bit = 0; /* writing 1 clears it and restarts the channels */
		pca_halted = 0;
	}
	pca_regs[PCA_MODE1] = (uint8_t)(next | restart_bit);
}

static void pca_write(uint8_t reg, uint8_t v) {
	if (reg == PCA_MODE1) {
		pca_write_mode1(v);
	} else if (reg <= PCA_LAST_LED) {
		pca_regs[reg] = v;
		if (reg >= PCA_LED0) pca_halted = 0; /* a channel written again runs */
	} else if (reg >= PCA_ALL_LED && reg < PCA_PRESCALE) {
		for (int ch = 0; ch < PCA_CHANNELS; ++ch) pca_regs[PCA_LED0 + 4 * ch + (reg - PCA_ALL_LED)] = v;
		pca_halted = 0;
	} else if (reg == PCA_PRESCALE) {
		if (pca_regs[PCA_MODE1] & PCA_SLEEP) pca_regs[PCA_PRESCALE] = v;
	} /* reserved registers and TestMode (0xFF): ignored */
	if (pca_regs[PCA_MODE2] & PCA_OCH) pca_update_outputs();
}

static uint8_t pca_read(uint8_t reg) {
	if (reg <= PCA_LAST_LED || reg == PCA_PRESCALE) return pca_regs[reg];
	return 0; /* ALL_LED and reserved registers read 0 */
}

static void pca_advance(void) {
	if (!(pca_regs[PCA_MODE1] & PCA_AI)) return;
	if (pca_ptr == PCA_LAST_LED || pca_ptr >= PCA_PRESCALE) pca_ptr = 0;
	else ++pca_ptr;
}

/* Does the device answer this 7-bit address? */
static int pca_answers(uint8_t address7) {
	uint8_t mode1 = pca_regs[PCA_MODE1];
	if (address7 == PCA_ADDRESS) return 1;
	if ((mode1 & PCA_ALLCALL) && address7 == pca_regs[PCA_ALLCALLADR] >> 1) return 1;
	for (int i = 0; i < 3; ++i)
		if ((mode1 & (0x08 >> i)) && address7 == pca_regs[PCA_SUBADR1 + i] >> 1) return 1;
	return 0;
}

static void pca_ack(uint8_t addr) {
	avr_raise_irq(pca_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, addr, 1));
}

static void pca_hook(avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	avr_twi_msg_irq_t v;
	v.u.v = value;
	if (v.u.twi.msg & TWI_COND_STOP) {
		if (pca_swrst_armed) {
			pca_power_on();
			pca_update_outputs();
		} else if (pca_selected) {
			pca_update_outputs();
		}
		pca_selected = pca_general_call = pca_swrst_armed = 0;
	}
	if (v.u.twi.msg & TWI_COND_START) { /* also a repeated START: a new address */
		uint8_t addr = v.u.twi.addr;
		pca_selected = pca_general_call = pca_swrst_armed = 0;
		pca_index = 0;
		if (addr == PCA_GENERAL_CALL) {
			pca_general_call = 1;
			pca_ack(addr);
		} else if (pca_answers(addr >> 1)) {
			pca_selected = addr;
			pca_ack(addr);
		}
	}
	if (pca_general_call && (v.u.twi.msg & TWI_COND_WRITE)) {
		/* only SWRST (0x06) as the first byte is acknowledged */
		if (pca_index++ == 0 && v.u.twi.data == PCA_SWRST) {
			pca_swrst_armed = 1;
			pca_ack(PCA_GENERAL_CALL);
		} else {
			pca_swrst_armed = 0;
		}
		return;
	}
	if (!pca_selected) return;
	if ((v.u.twi.msg & TWI_COND_WRITE) && !(pca_selected & 1)) {
		pca_ack((uint8_t)pca_selected);
		if (pca_index++ == 0) {
			pca_ptr = v.u.twi.data;
		} else {
			pca_write(pca_ptr, v.u.twi.data);
			pca_advance();
		}
	}
	if ((v.u.twi.msg & TWI_COND_READ) && (pca_selected & 1)) {
		avr_raise_irq(pca_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, (uint8_t)pca_selected, pca_read(pca_ptr)));
		pca_advance();
	}
}

static void pca_attach(void) {
	static const char *names[2] = {"8>pca9685.out", "32<pca9685.in"};
	pca_irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
	avr_irq_register_notify(pca_irq + TWI_IRQ_OUTPUT, pca_hook, NULL);
	avr_connect_irq(pca_irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), pca_irq + TWI_IRQ_OUTPUT);
	pca_power_on();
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
	fprintf(stderr, "usage: bridge ELF [--pulses FILE] [--pca9685 FILE] [--soft-start FILE] [--reset-on-open [--boot-ms MS]]\n");
	return 2;
}

int main(int argc, char **argv) {
	const char *elf = NULL, *pulses_path = NULL, *pca_path = NULL, *soft_path = NULL;
	for (int i = 1; i < argc; ++i) {
		if (!strcmp(argv[i], "--pulses") && i + 1 < argc) pulses_path = argv[++i];
		else if (!strcmp(argv[i], "--pca9685") && i + 1 < argc) pca_path = argv[++i];
		else if (!strcmp(argv[i], "--soft-start") && i + 1 < argc) soft_path = argv[++i];
		else if (!strcmp(argv[i], "--reset-on-open")) reset_on_open = 1;
		else if (!strcmp(argv[i], "--boot-ms") && i + 1 < argc) boot_ms = (unsigned)atoi(argv[++i]);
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

	/* The pty: raw on both sides; the slave stays open here (unless --reset-on-open) so that
	 * bytes sent before the host opens it (the boot banner) wait in the terminal and a host
	 * close is not a hangup. */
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
	if (reset_on_open) {
		close(slave); /* the host's open is the reset; POLLHUP says nobody has it open */
		host_present = 0;
	}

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
		if ((iter & 0xFFF) == 0) {
			if (reset_on_open) watch_port();
			pace();
		}
	}
}
