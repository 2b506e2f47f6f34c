/*
 * cable-d9-harness: one Arduino Uno running the D.9-compatible sketch in simavr, with
 * its serial port on a pseudo-terminal and its servos driving a tendon plant.
 *
 *   cable-d9-harness --firmware d9.elf [--no-reset-on-open] [--pulses FILE]
 *                    [--counts-per-move C] [--coast-tau S] [--duration S]
 *                    [--watch-stdin] [--control-stdin] [--noise-rate P]
 *                    [--noise-seed N] [--reset-at S] [--stall I:FROM[:TO]]
 *
 * The same harness runs any sketch for these pins (d9.elf, cable-fw.elf).
 *
 * It prints "pty PATH" on stdout once the board runs; a host opens PATH like a real
 * port. The board, in emulated time paced to the wall clock:
 *
 * - UART0 at the firmware's baud rate (9600): bytes from the host are handed to the
 *   AVR one per 10 bit times, bytes the AVR transmits go to the terminal as simavr's
 *   UART emits them (paced by its UDRE timing). Bytes written while no host has the
 *   port open are lost, as on a USB serial link.
 * - When a host opens the port (the terminal's slave side stops reporting a hang-up),
 *   the AVR resets (the Uno's DTR reset) and stays silent for the bootloader's 0.5 s;
 *   bytes that arrive meanwhile are lost. --no-reset-on-open disables this (a rig whose
 *   reset line is cut, or a Leonardo-style board).
 * - The widths of the pulses on pins 3, 5 and 6 are measured; each drives a tendon at a
 *   speed proportional to the width's distance from that servo's trimmed stop (wind,
 *   positive, below the stop), with a first-order lag (time constant --coast-tau) so that
 *   a servo coasts briefly after its pulse returns to the stop, and stops when pulses
 *   cease for 30 ms (a reset). Each tendon's travel toggles its encoder pin (2, 4, 7) at
 *   every whole count: one edge per count.
 * - The net signed edges each tendon made (wind positive) are the truth the host never
 *   sees: written to --pulses FILE every 20 ms and at exit, replaced atomically, as
 *   "p1 p2 p3 moving z1 z2 z3 e1 e2 e3": the net edges, whether a tendon moves (0 or
 *   1), the net edges when the last '7' reached the firmware, and the edges since the
 *   counters were last zeroed ('7' or a reset) as the int16 they should show.
 *
 * Calibration of the plant: --counts-per-move C (default 5, the median step of the
 * thesis' Appendix A, see docs/simulated-boards.md) is the number of counts of one 200
 * ms move at the listing's usual trim offset of 3 Servo steps (3 * 1856 / 180 us); servo
 * 2 winds at 4 steps and so a third faster.
 *
 * The reset cause: the harness sets the MCU status register as the hardware would, PORF
 * at power-up and EXTRF for a reset by the reset pin (the host opening the port, or an
 * injected reset); simavr has no bootloader, so the sketch reads it unchanged.
 *
 * Faults, for the tests of cable-fw (without them the board behaves as before):
 * - --noise-rate P: each byte from the board to the host is, with probability P, hit by
 *   line noise: half of the hits flip one random bit of it, half insert one random byte
 *   before it. --noise-seed N seeds the generator (default 1).
 * - --reset-at S: a reset by the reset pin at S seconds of emulated time (as the reset
 *   button: positions on the board restart at zero, the bootloader's silence follows).
 * - --stall I:FROM[:TO]: tendon I (1-3) is jammed from FROM to TO seconds (no TO: for
 *   ever): it does not move whatever its servo is told, and its encoder stays still.
 * - --control-stdin (implies --watch-stdin): lines on standard input inject faults now:
 *   "stall I", "free I", "reset", "noise P".
 *
 * Exit: SIGINT/SIGTERM, --duration, or (--watch-stdin) standard input closing, so that
 * a harness never outlives the program that started it; status 0. Bad arguments: 2.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>
#include <avr_ioport.h>
#include <avr_uart.h>

#define F_CPU 16000000.0
#define BAUD 9600.0
#define BYTE_CYCLES ((avr_cycle_count_t)(F_CPU * 10.0 / BAUD))
#define PLANT_CYCLES 1600      /* plant step: 100 us */
#define IO_CYCLES 16000        /* terminal poll and pacing: 1 ms */
#define PULSE_TIMEOUT_S 0.030  /* no pulse this long: the servo stops */
#define BOOT_SILENCE_S 0.5     /* the Uno's bootloader after a reset */
/* A width this close to the stop does not turn the servo: the deadband of a
 * continuous-rotation servo. It covers the 1500 us that Servo.attach sends until the
 * loop's first write of the stop (13, 18 and 2 us from D.9's stops), which would
 * otherwise nudge the tendons at every reset; a move is 30-41 us off its stop. */
#define DEADBAND_US 20.0

/* The trimmed stops of D.9's active (middle-section) values, as pulse widths:
 * 544 + value * (2400 - 544) / 180 in integer arithmetic, as Servo.write computes. */
static const int STOP_DEG[3] = {94, 91, 93};

struct tendon {
	double stop_us;           /* pulse width at which the servo stands still */
	double width_us;          /* the last pulse width measured */
	avr_cycle_count_t rise;   /* cycle of the last rising edge */
	int high;
	double last_pulse_t;      /* time of the last falling edge (s) */
	double v;                 /* speed now (counts/s, wind positive) */
	double x;                 /* travel (counts); the encoder level is floor(x) mod 2 */
	long long pulses;         /* net signed edges made */
	long long pulses_at_zero; /* `pulses` when '7' last reached the firmware */
	unsigned long long edges; /* edges since the counters were last zeroed */
	avr_irq_t *encoder;
	int jammed;               /* a stall injected: the tendon does not move */
	double stall_from, stall_to; /* --stall window (s); from < 0: none */
};

static struct {
	avr_t *avr;
	struct tendon t[3];
	double gain;              /* counts/s per us of distance from the stop */
	double tau;               /* coast time constant (s) */
	int master;
	int reset_on_open;
	int host;                 /* the slave side is open */
	double hold_until;        /* the bootloader's silence ends (s); CPU halted till then */
	unsigned char rx[4096];   /* bytes from the host not yet given to the AVR */
	size_t rx_len;
	avr_cycle_count_t next_rx;
	avr_irq_t *uart_in;
	const char *pulses_path;
	int watch_stdin;          /* exit when standard input closes */
	int control_stdin;        /* standard input carries fault commands */
	char ctl[256];            /* a partial control line */
	size_t ctl_len;
	double noise_rate;        /* per byte, board to host */
	unsigned long long rng;   /* xorshift64* state */
	double reset_at;          /* an injected reset (s); < 0: none */
	double next_report;
	/* Time: emulated cycles, including those of the halted bootloader. */
	avr_cycle_count_t base, last_cycle;
} h;

static volatile sig_atomic_t stop_requested;

static void on_signal(int sig) {
	(void)sig;
	stop_requested = 1;
}

static avr_cycle_count_t now_cycles(void) {
	/* avr->cycle restarts at a reset: keep a monotonic count across. */
	if (h.avr->cycle < h.last_cycle)
		h.base += h.last_cycle;
	h.last_cycle = h.avr->cycle;
	return h.base + h.avr->cycle;
}


static double wall_s(void) {
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void servo_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	struct tendon *t = param;
	avr_cycle_count_t c = now_cycles();
	if (value && !t->high) {
		t->rise = c;
	} else if (!value && t->high) {
		double w = (double)(c - t->rise) / F_CPU * 1e6;
		if (w > 400.0 && w < 2600.0) {
			t->width_us = w;
			t->last_pulse_t = (double)c / F_CPU;
		}
	}
	t->high = value != 0;
}

static double uniform(void) {
	h.rng ^= h.rng >> 12;
	h.rng ^= h.rng << 25;
	h.rng ^= h.rng >> 27;
	return (double)((h.rng * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	if (!h.host)
		return; /* nobody has the port: the byte is lost */
	unsigned char b = (unsigned char)value;
	if (h.noise_rate > 0 && uniform() < h.noise_rate) {
		if (uniform() < 0.5) {
			b ^= (unsigned char)(1u << (int)(uniform() * 8.0));
		} else {
			unsigned char extra = (unsigned char)(uniform() * 256.0);
			if (write(h.master, &extra, 1) < 0 && errno != EAGAIN && errno != EIO)
				perror("cable-d9-harness: write");
		}
	}
	/* Non-blocking: a host that does not read loses bytes, as on USB. */
	if (write(h.master, &b, 1) < 0 && errno != EAGAIN && errno != EIO)
		perror("cable-d9-harness: write");
}

static void write_pulses(int final) {
	if (!h.pulses_path)
		return;
	char tmp[4096];
	snprintf(tmp, sizeof tmp, "%s.tmp", h.pulses_path);
	FILE *f = fopen(tmp, "w");
	if (!f)
		return;
	int moving = 0;
	for (int i = 0; i < 3; i++)
		moving |= h.t[i].v != 0.0;
	fprintf(f, "%lld %lld %lld %d %lld %lld %lld %d %d %d\n", h.t[0].pulses, h.t[1].pulses, h.t[2].pulses,
		moving && !final, h.t[0].pulses_at_zero, h.t[1].pulses_at_zero, h.t[2].pulses_at_zero,
		(int16_t)(uint16_t)h.t[0].edges, (int16_t)(uint16_t)h.t[1].edges, (int16_t)(uint16_t)h.t[2].edges);
	fclose(f);
	rename(tmp, h.pulses_path);
}

/* Drives encoder pin `bit` of port D to `level`. The level is also declared as the
 * pin's external pull, because simavr re-asserts an input's internal pull-up (PORT bit
 * 1, as D.9 sets) on every write to PORTD (the servo pulses write it every few ms),
 * which would otherwise override the encoder and count false edges. */
static uint8_t encoder_levels;
static void drive_encoder(struct tendon *t, int bit, int level) {
	encoder_levels = (uint8_t)((encoder_levels & ~(1u << bit)) | ((level & 1u) << bit));
	avr_ioport_external_t ext = {.name = 'D', .mask = (1u << 2) | (1u << 4) | (1u << 7), .value = encoder_levels};
	avr_ioctl(h.avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
	avr_raise_irq(t->encoder, (uint32_t)(level & 1));
}

static const int servo_bit[3] = {3, 5, 6}, encoder_bit[3] = {2, 4, 7};
#define ENCODER_MASK ((1u << 2) | (1u << 4) | (1u << 7))
#define PIND_ADDR 0x29 /* PIND in the ATmega328P's data space */

static void plant_step(double dt, double t_now) {
	for (int i = 0; i < 3; i++) {
		struct tendon *t = &h.t[i];
		if (t->stall_from >= 0 && t_now >= t->stall_from && (t->stall_to < 0 || t_now < t->stall_to))
			t->jammed = 1;
		else if (t->stall_from >= 0 && t->stall_to >= 0 && t_now >= t->stall_to)
			t->jammed = 0;
		if (t->jammed) {
			t->v = 0.0; /* jammed: neither the servo nor the encoder moves */
			continue;
		}
		double cmd = 0.0;
		if (t_now - t->last_pulse_t < PULSE_TIMEOUT_S && t->width_us > 0) {
			double d = t->stop_us - t->width_us; /* wind below the stop */
			if (fabs(d) > DEADBAND_US)
				cmd = h.gain * d;
		}
		t->v += (cmd - t->v) * (1.0 - exp(-dt / h.tau));
		/* The servo stops in finite time: below 2 counts/s (about 100 ms after a move,
		 * 0.08 counts short of the exponential's limit) it stands still. */
		if (cmd == 0.0 && fabs(t->v) < 2.0)
			t->v = 0.0;
		double x0 = t->x;
		t->x += t->v * dt;
		long long e0 = (long long)floor(x0), e1 = (long long)floor(t->x);
		if (e1 != e0) {
			t->pulses += e1 - e0;
			t->edges += (unsigned long long)(e1 > e0 ? e1 - e0 : e0 - e1);
			if (getenv("CABLE_HARNESS_DEBUG"))
				fprintf(stderr, "t=%.4f tendon %d x=%.3f v=%.2f width=%.1f pulses=%lld\n", t_now, i, t->x, t->v, t->width_us, t->pulses);
			/* One edge per whole count; several in one step are sent one by one. */
			long long n = e1 > e0 ? e1 - e0 : e0 - e1;
			long long level = e0;
			for (long long k = 0; k < n; k++) {
				level += e1 > e0 ? 1 : -1;
				drive_encoder(t, encoder_bit[i], (int)(level & 1));
			}
		}
	}
}

#define MCUSR_ADDR 0x54 /* MCUSR in the ATmega328P's data space */
#define MCUSR_PORF 0x01
#define MCUSR_EXTRF 0x02

static void reset_board(double t_now) {
	avr_reset(h.avr);
	h.avr->data[MCUSR_ADDR] = MCUSR_EXTRF; /* the reset pin (DTR, or the button) */
	h.rx_len = 0;
	for (int i = 0; i < 3; i++)
		h.t[i].edges = 0; /* the counters restart at zero */
	h.hold_until = t_now + BOOT_SILENCE_S;
	for (int i = 0; i < 3; i++) {
		h.t[i].high = 0;
		h.t[i].width_us = 0;
	}
	/* The encoders stay where they are, and on a real AVR PIND shows them through a
	 * reset. simavr's reset clears PIND while the pins' IRQs keep their levels (so
	 * raising them again is filtered out): put the levels back, or the sketch would
	 * read a wrong initial state and miss the next edge of a pin that was high. */
	h.avr->data[PIND_ADDR] = (uint8_t)((h.avr->data[PIND_ADDR] & ~ENCODER_MASK) | (encoder_levels & ENCODER_MASK));
}

static void control_line(const char *l, double t_now) {
	int i;
	double p;
	if (sscanf(l, "stall %d", &i) == 1 && i >= 1 && i <= 3) {
		h.t[i - 1].jammed = 1;
		h.t[i - 1].stall_from = -1.0;
	} else if (sscanf(l, "free %d", &i) == 1 && i >= 1 && i <= 3) {
		h.t[i - 1].jammed = 0;
		h.t[i - 1].stall_from = -1.0;
	} else if (!strncmp(l, "reset", 5)) {
		reset_board(t_now);
	} else if (sscanf(l, "noise %lf", &p) == 1 && p >= 0 && p <= 1) {
		h.noise_rate = p;
	} else if (*l) {
		fprintf(stderr, "cable-d9-harness: unknown control line '%s'\n", l);
	}
}

static void poll_stdin(double t_now) {
	struct pollfd p = {.fd = 0, .events = POLLIN};
	if (poll(&p, 1, 0) <= 0)
		return;
	char buf[256];
	ssize_t n = read(0, buf, sizeof buf);
	if (n <= 0) {
		stop_requested = 1;
		return;
	}
	if (!h.control_stdin)
		return;
	for (ssize_t k = 0; k < n; k++) {
		if (buf[k] == '\n') {
			h.ctl[h.ctl_len] = 0;
			control_line(h.ctl, t_now);
			h.ctl_len = 0;
		} else if (h.ctl_len + 1 < sizeof h.ctl) {
			h.ctl[h.ctl_len++] = buf[k];
		}
	}
}

static void poll_terminal(double t_now) {
	struct pollfd p = {.fd = h.master, .events = POLLIN};
	int host = 0;
	if (poll(&p, 1, 0) >= 0)
		host = !(p.revents & POLLHUP);
	if (host && !h.host && h.reset_on_open)
		reset_board(t_now);
	h.host = host;
	if (!host)
		return;
	if (p.revents & POLLIN) {
		unsigned char buf[256];
		ssize_t n = read(h.master, buf, sizeof buf);
		for (ssize_t i = 0; i < n; i++) {
			if (t_now < h.hold_until)
				continue; /* lost in the bootloader */
			if (h.rx_len < sizeof h.rx)
				h.rx[h.rx_len++] = buf[i];
		}
	}
}

static int usage(const char *why) {
	fprintf(stderr,
		"cable-d9-harness: %s\n"
		"usage: cable-d9-harness --firmware ELF [--no-reset-on-open] [--pulses FILE]\n"
		"                        [--counts-per-move C] [--coast-tau S] [--duration S]\n"
		"                        [--watch-stdin] [--control-stdin] [--noise-rate P]\n"
		"                        [--noise-seed N] [--reset-at S] [--stall I:FROM[:TO]]\n",
		why);
	return 2;
}

static int parse_positive(const char *s, double *out) {
	char *end;
	double v = strtod(s, &end);
	if (end == s || *end || !(v > 0) || !isfinite(v))
		return -1;
	*out = v;
	return 0;
}

int main(int argc, char **argv) {
	const char *elf = NULL;
	double counts_per_move = 5.0, duration = 0.0;
	h.tau = 0.04;
	h.reset_on_open = 1;
	h.rng = 1;
	h.reset_at = -1.0;
	for (int i = 0; i < 3; i++)
		h.t[i].stall_from = h.t[i].stall_to = -1.0;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		const char *v = i + 1 < argc ? argv[i + 1] : NULL;
		if (!strcmp(a, "--firmware") && v) {
			elf = v;
			i++;
		} else if (!strcmp(a, "--pulses") && v) {
			h.pulses_path = v;
			i++;
		} else if (!strcmp(a, "--counts-per-move") && v) {
			if (parse_positive(v, &counts_per_move))
				return usage("--counts-per-move needs a positive number of counts");
			i++;
		} else if (!strcmp(a, "--coast-tau") && v) {
			if (parse_positive(v, &h.tau))
				return usage("--coast-tau needs a positive number of seconds");
			i++;
		} else if (!strcmp(a, "--duration") && v) {
			if (parse_positive(v, &duration))
				return usage("--duration needs a positive number of seconds");
			i++;
		} else if (!strcmp(a, "--watch-stdin")) {
			h.watch_stdin = 1;
		} else if (!strcmp(a, "--control-stdin")) {
			h.watch_stdin = h.control_stdin = 1;
		} else if (!strcmp(a, "--noise-rate") && v) {
			char *end;
			h.noise_rate = strtod(v, &end);
			if (end == v || *end || !(h.noise_rate >= 0 && h.noise_rate <= 1))
				return usage("--noise-rate needs a probability from 0 to 1");
			i++;
		} else if (!strcmp(a, "--noise-seed") && v) {
			char *end;
			h.rng = strtoull(v, &end, 10);
			if (end == v || *end)
				return usage("--noise-seed needs a whole number");
			if (!h.rng)
				h.rng = 1; /* xorshift needs a non-zero state */
			i++;
		} else if (!strcmp(a, "--reset-at") && v) {
			if (parse_positive(v, &h.reset_at))
				return usage("--reset-at needs a positive number of seconds");
			i++;
		} else if (!strcmp(a, "--stall") && v) {
			int k, used = 0;
			double from, to = -1.0;
			int got = sscanf(v, "%d:%lf%n:%lf%n", &k, &from, &used, &to, &used);
			if (got < 2 || k < 1 || k > 3 || from < 0 || (size_t)used != strlen(v) || (got == 3 && to <= from))
				return usage("--stall needs TENDON:FROM[:TO], tendon 1-3, seconds FROM < TO");
			h.t[k - 1].stall_from = from;
			h.t[k - 1].stall_to = got == 3 ? to : -1.0;
			i++;
		} else if (!strcmp(a, "--no-reset-on-open")) {
			h.reset_on_open = 0;
		} else {
			char why[256];
			snprintf(why, sizeof why, "unknown or incomplete argument '%s'", a);
			return usage(why);
		}
	}
	if (!elf)
		return usage("--firmware ELF is required");
	if (access(elf, R_OK)) {
		fprintf(stderr, "cable-d9-harness: cannot read the firmware %s: %s\n", elf, strerror(errno));
		return 2;
	}
	/* 3 Servo steps of 1856/180 us make `counts_per_move` counts in 0.2 s. */
	h.gain = counts_per_move / 0.2 / (3.0 * 1856.0 / 180.0);

	elf_firmware_t fw;
	memset(&fw, 0, sizeof fw);
	if (elf_read_firmware(elf, &fw)) {
		fprintf(stderr, "cable-d9-harness: %s is not an AVR ELF file simavr can load\n", elf);
		return 2;
	}
	h.avr = avr_make_mcu_by_name("atmega328p");
	if (!h.avr) {
		fprintf(stderr, "cable-d9-harness: this simavr has no atmega328p\n");
		return 1;
	}
	avr_init(h.avr);
	avr_load_firmware(h.avr, &fw);
	h.avr->frequency = (uint32_t)F_CPU;
	h.avr->data[MCUSR_ADDR] = MCUSR_PORF; /* power-on */
	h.avr->log = 0;

	/* The serial port: no echo of output on simavr's console. */
	uint32_t flags = 0;
	avr_ioctl(h.avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
	flags &= ~AVR_UART_FLAG_STDIO;
	avr_ioctl(h.avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_irq_register_notify(avr_io_getirq(h.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out, NULL);
	h.uart_in = avr_io_getirq(h.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);

	for (int i = 0; i < 3; i++) {
		struct tendon *t = &h.t[i];
		t->stop_us = 544 + STOP_DEG[i] * (2400 - 544) / 180;
		t->x = 0.5;
		t->last_pulse_t = -1.0;
		t->encoder = avr_io_getirq(h.avr, AVR_IOCTL_IOPORT_GETIRQ('D'), encoder_bit[i]);
		avr_irq_register_notify(avr_io_getirq(h.avr, AVR_IOCTL_IOPORT_GETIRQ('D'), servo_bit[i]), servo_pin, t);
		drive_encoder(t, encoder_bit[i], 0);
	}

	h.master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
	if (h.master < 0 || grantpt(h.master) || unlockpt(h.master)) {
		perror("cable-d9-harness: cannot create a pseudo-terminal");
		return 1;
	}
	const char *slave = ptsname(h.master);
	/* Raw mode on the pair until a host sets its own. */
	int sfd = open(slave, O_RDWR | O_NOCTTY);
	if (sfd >= 0) {
		struct termios tio;
		if (!tcgetattr(sfd, &tio)) {
			cfmakeraw(&tio);
			cfsetispeed(&tio, B9600);
			cfsetospeed(&tio, B9600);
			tcsetattr(sfd, TCSANOW, &tio);
		}
		close(sfd);
	}
	signal(SIGINT, on_signal);
	signal(SIGTERM, on_signal);
	signal(SIGPIPE, SIG_IGN);
	printf("pty %s\n", slave);
	fflush(stdout);

	double wall0 = wall_s();
	avr_cycle_count_t next_plant = 0, next_io = 0, next_plant_wall = 0;
	double next_poll_wall = 0.0;
	h.next_rx = 0;
	while (!stop_requested) {
		avr_cycle_count_t c = now_cycles();
		double t = (double)c / F_CPU;
		if (duration > 0 && t >= duration)
			break;
		if (t < h.hold_until) {
			/* The bootloader: the sketch does not run; time and the plant go on. */
			h.base += PLANT_CYCLES;
		} else {
			/* A few instructions at a time: the bookkeeping below needs no finer
			 * grain (pulse widths are timed exactly by the pin notifications). */
			int state = cpu_Running;
			for (int k = 0; k < 32 && state != cpu_Done && state != cpu_Crashed; k++)
				state = avr_run(h.avr);
			if (state == cpu_Done || state == cpu_Crashed) {
				fprintf(stderr, "cable-d9-harness: the AVR stopped (state %d)\n", state);
				break;
			}
		}
		c = now_cycles();
		t = (double)c / F_CPU;
		while (c >= next_plant) {
			plant_step((double)PLANT_CYCLES / F_CPU, t);
			next_plant += PLANT_CYCLES;
		}
		if (c >= h.next_rx && h.rx_len > 0 && t >= h.hold_until) {
			if (h.rx[0] == '7') {
				/* The firmware zeroes its counters at its next loop pass: the host
				 * sends '7' to a board at rest, so this is the moment. */
				for (int i = 0; i < 3; i++) {
					h.t[i].pulses_at_zero = h.t[i].pulses;
					h.t[i].edges = 0;
				}
			}
			avr_raise_irq(h.uart_in, h.rx[0]);
			memmove(h.rx, h.rx + 1, --h.rx_len);
			h.next_rx = c + BYTE_CYCLES;
		}
		if (c >= next_plant_wall) {
			/* The terminal is watched by the wall clock, so that a host closing the
			 * port and the next one opening it are told apart even when emulation
			 * runs behind. */
			next_plant_wall = c + PLANT_CYCLES;
			double w = wall_s();
			if (w >= next_poll_wall) {
				next_poll_wall = w + 0.0005;
				poll_terminal(t);
			}
		}
		if (c >= next_io) {
			next_io = c + IO_CYCLES;
			if (h.watch_stdin)
				poll_stdin(t);
			if (h.reset_at >= 0 && t >= h.reset_at) {
				h.reset_at = -1.0;
				reset_board(t);
			}
			if (t >= h.next_report) {
				write_pulses(0);
				h.next_report = t + 0.02;
			}
			/* Pace emulated time to the wall clock. */
			double ahead = t - (wall_s() - wall0);
			if (ahead > 0.002) {
				struct timespec ts = {0, (long)(ahead * 1e9)};
				nanosleep(&ts, NULL);
			}
		}
	}
	write_pulses(1);
	return 0;
}
