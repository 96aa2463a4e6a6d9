/*
 * pty_link.c: see pty_link.h.
 */
#define _GNU_SOURCE
#include "pty_link.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include "avr_uart.h"

static void out_push(pty_link_t *p, uint8_t byte)
{
	if (!p->attached) {
		p->dropped_detached++;
		return;
	}
	if (p->out_len == PTY_OUT_RING) {
		p->dropped_full++;
		return;
	}
	p->out[(p->out_head + p->out_len) % PTY_OUT_RING] = byte;
	p->out_len++;
}

static void feed_uart(pty_link_t *p)
{
	/* Raising the input IRQ can make the UART raise XOFF (FIFO full), which clears xon. */
	while (p->xon && p->in_len) {
		uint8_t byte = p->in[p->in_head];
		p->in_head = (p->in_head + 1) % PTY_IN_RING;
		p->in_len--;
		avr_raise_irq(p->uart_input, byte);
	}
}

static void uart_output_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	out_push((pty_link_t *)param, (uint8_t)value);
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)value;
	pty_link_t *p = param;
	p->xon = 1;
	feed_uart(p);
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	pty_link_t *p = param;
	p->xon = !value;
	if (p->xon)
		feed_uart(p);
}

static int point_link(const char *link, const char *target)
{
	char tmp[600];
	struct stat st;
	if (lstat(link, &st) == 0 && !S_ISLNK(st.st_mode)) {
		fprintf(stderr, "imu_sim: %s exists and is not a symlink; refusing to replace it\n", link);
		return -1;
	}
	snprintf(tmp, sizeof(tmp), "%s.tmp-%d", link, (int)getpid());
	unlink(tmp);
	if (symlink(target, tmp) != 0 || rename(tmp, link) != 0) {
		fprintf(stderr, "imu_sim: cannot create the link %s: %s\n", link, strerror(errno));
		unlink(tmp);
		return -1;
	}
	return 0;
}

int pty_link_open(pty_link_t *p, avr_t *avr, char uart, const char *link_path)
{
	int slave = -1;
	memset(p, 0, sizeof(*p));
	p->avr = avr;
	p->uart = uart;
	p->xon = 1;   /* until the UART says otherwise; bytes before RXEN are lost as on hardware */
	if (openpty(&p->master, &slave, p->slave_name, NULL, NULL) != 0) {
		fprintf(stderr, "imu_sim: cannot create a pseudo-terminal: %s\n", strerror(errno));
		return -1;
	}
	/* Raw, no echo: every byte value passes both ways untranslated. The settings stay with the
	   pty while the master is open; not holding the slave lets us see the host open it. */
	struct termios tio;
	if (tcgetattr(slave, &tio) == 0) {
		cfmakeraw(&tio);
		tcsetattr(slave, TCSANOW, &tio);
	}
	close(slave);
	/* Packet mode: the master also learns when the host flushes its input, which pyserial
	   does on every open; that is how a reopen is noticed even when the close and the open
	   fall between two looks at the hang-up flag. */
	int one = 1;
	if (ioctl(p->master, TIOCPKT, &one) != 0) {
		fprintf(stderr, "imu_sim: cannot put the pty in packet mode: %s\n", strerror(errno));
		close(p->master);
		p->master = -1;
		return -1;
	}
	fcntl(p->master, F_SETFL, fcntl(p->master, F_GETFL) | O_NONBLOCK);
	fcntl(p->master, F_SETFD, FD_CLOEXEC);

	if (link_path && *link_path) {
		snprintf(p->link_path, sizeof(p->link_path), "%s", link_path);
		if (point_link(p->link_path, p->slave_name) != 0) {
			close(p->master);
			p->master = -1;
			p->link_path[0] = 0;
			return -1;
		}
	}

	uint32_t flags = 0;
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(uart), &flags);
	/* STDIO would print the binary stream through the logger; POLL_SLEEP usleeps on every
	   UCSRnA read, which slows a busy UART about 30x. */
	flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(uart), &flags);

	avr_irq_t *out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUTPUT);
	avr_irq_t *xon = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUT_XON);
	avr_irq_t *xoff = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUT_XOFF);
	p->uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_INPUT);
	if (!out || !xon || !xoff || !p->uart_input) {
		fprintf(stderr, "imu_sim: this MCU has no UART%c\n", uart);
		pty_link_close(p);
		return -1;
	}
	avr_irq_register_notify(out, uart_output_hook, p);
	avr_irq_register_notify(xon, uart_xon_hook, p);
	avr_irq_register_notify(xoff, uart_xoff_hook, p);
	return 0;
}

static int host_attached(const pty_link_t *p)
{
	struct pollfd pfd = {.fd = p->master, .events = POLLIN};
	if (poll(&pfd, 1, 0) < 0)
		return p->attached;
	return !(pfd.revents & POLLHUP);
}

void pty_link_service(pty_link_t *p)
{
	if (p->master < 0)
		return;
	int attached = host_attached(p);
	if (attached != p->attached) {
		p->attached = attached;
		if (attached) {
			p->attaches++;
		} else {
			p->out_len = 0;   /* nobody to deliver to */
			p->in_len = 0;
		}
		if (p->on_attach)
			p->on_attach(p->ctx, attached);
	}
	if (!p->attached)
		return;
	/* Host -> UART. In packet mode every read starts with a status byte: 0 and data, or
	   control bits alone. */
	while (p->in_len < PTY_IN_RING) {
		uint8_t buf[257];
		size_t room = PTY_IN_RING - p->in_len;
		ssize_t n = read(p->master, buf, 1 + (room < 256 ? room : 256));
		if (n <= 0)
			break;   /* EAGAIN, or EIO when the host just closed: the next poll tells */
		if (buf[0] != TIOCPKT_DATA) {
			if ((buf[0] & TIOCPKT_FLUSHREAD) && p->on_host_flush)
				p->on_host_flush(p->ctx);
			continue;
		}
		for (ssize_t i = 1; i < n; i++)
			p->in[(p->in_head + p->in_len + (size_t)i - 1) % PTY_IN_RING] = buf[i];
		p->in_len += (size_t)(n - 1);
		p->bytes_from_host += (uint64_t)(n - 1);
	}
	feed_uart(p);
	/* UART -> host. */
	while (p->out_len) {
		size_t chunk = PTY_OUT_RING - p->out_head;
		if (chunk > p->out_len)
			chunk = p->out_len;
		ssize_t n = write(p->master, p->out + p->out_head, chunk);
		if (n <= 0)
			break;   /* the host is not reading fast enough: keep the backlog */
		p->out_head = (p->out_head + (size_t)n) % PTY_OUT_RING;
		p->out_len -= (size_t)n;
		p->bytes_to_host += (uint64_t)n;
	}
}

int pty_link_wait_fd(const pty_link_t *p)
{
	return p->attached ? p->master : -1;
}

void pty_link_close(pty_link_t *p)
{
	if (p->link_path[0]) {
		char target[sizeof(p->slave_name)];
		ssize_t n = readlink(p->link_path, target, sizeof(target) - 1);
		if (n > 0) {
			target[n] = 0;
			if (strcmp(target, p->slave_name) == 0)
				unlink(p->link_path);
		}
		p->link_path[0] = 0;
	}
	if (p->master >= 0)
		close(p->master);
	p->master = -1;
}
