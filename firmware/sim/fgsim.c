/*
 * fgsim: run the flowgraph firmware on an emulated ATmega328P (libsimavr) at real-time speed.
 *
 *   fgsim [--freq HZ] [--boot-ms MS] [--no-reset-on-open] firmware.elf
 *
 * The board's UART0 is a pseudo-terminal; its path is the first line on stdout:
 *
 *   pty /dev/pts/7
 *
 * Then stdin takes one control command per line, each answered by one line on stdout:
 *
 *   adc <channel> <millivolts>   set an analog input (A0..A7)          -> ok
 *   steps?                       STEP pulses per axis, signed by DIR   -> steps <c0> <c1> <c2>
 *   clock?                       emulated time                         -> clock <cycles> <microseconds>
 *   speed?                       emulated time / wall time so far      -> speed <ratio> <lag events>
 *   reset                        reset the MCU (as DTR does on a Uno)  -> ok
 *   unplug                       close the port (a pulled USB cable)   -> ok
 *   replug                       a new port (the MCU resets on open)   -> pty <path>
 *   quit                         exit (so does end of file on stdin)   -> bye
 *
 * Like a real Uno (whose DTR line pulses RESET), the MCU is reset when a client opens the pty, and is
 * held in reset for --boot-ms (default 20 ms, standing in for the bootloader; bytes sent meanwhile are
 * lost), so the banner reaches whoever opened the port. --no-reset-on-open keeps it running instead.
 * While no client has the pty open, the board's output is discarded.
 *
 * Own pty bridge rather than simavr's uart_pty part: that one always links /tmp/simavr-uart0 (parallel
 * runs collide), runs a thread, and its uart_pty_stop can hang when the program handles SIGINT. Here one
 * thread runs the AVR in slices of SLICE_US emulated microseconds; between slices it moves bytes between
 * the pty and the UART (honouring the UART's XON/XOFF input flow control), answers control commands and
 * sleeps (in ppoll, so input wakes it) until the wall clock catches up with the emulated clock.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

#define SLICE_US 250          /* emulated time run between I/O polls */
#define MAX_LAG_NS 200000000  /* behind the wall clock by more than this: give up catching up */
#define N_AXES 3

static avr_t *avr;
static FILE *ctl;  /* the real stdout: control replies only (library chatter goes to stderr) */

/* ---- STEP pulse counting ------------------------------------------------------------------------ */
/* STEP D4/D6/D8, DIR D5/D7/D9 (PROTOCOL.md); DIR high counts up. */
static const char STEP_PORT[N_AXES] = {'D', 'D', 'B'};
static const int STEP_PIN[N_AXES] = {4, 6, 0};
static const char DIR_PORT[N_AXES] = {'D', 'D', 'B'};
static const int DIR_PIN[N_AXES] = {5, 7, 1};

static int64_t step_count[N_AXES];
static int step_level[N_AXES];
static int dir_level[N_AXES];

static void step_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    int k = (int)(intptr_t)param;
    int level = value ? 1 : 0;
    if (level && !step_level[k]) step_count[k] += dir_level[k] ? 1 : -1;
    step_level[k] = level;
}

static void dir_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    dir_level[(int)(intptr_t)param] = value ? 1 : 0;
}

/* ---- UART <-> pty ------------------------------------------------------------------------------- */
static int pty_master = -1;
static int client_open;     /* a client has the slave side open */
static int reset_on_open = 1;
static unsigned boot_ms = 20;
static uint64_t boot_until;  /* wall ns: MCU held in reset until then */
static avr_irq_t *uart_in;
static int uart_xon = 1;

static uint8_t rx_buf[4096];  /* host -> board, waiting for XON */
static size_t rx_len;
static uint8_t tx_buf[65536]; /* board -> host, waiting for the pty */
static size_t tx_len;
static uint64_t tx_dropped;

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (tx_len < sizeof tx_buf) tx_buf[tx_len++] = (uint8_t)value;
    else tx_dropped++;
}

static void feed_uart(void) {
    size_t i = 0;
    while (i < rx_len && uart_xon) avr_raise_irq(uart_in, rx_buf[i++]);  /* may call xoff_hook */
    memmove(rx_buf, rx_buf + i, rx_len - i);
    rx_len -= i;
}

static void xon_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)value;
    (void)param;
    uart_xon = 1;
}

static void xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)value;
    (void)param;
    uart_xon = 0;
}

static void pty_read(void) {
    while (rx_len < sizeof rx_buf) {
        ssize_t n = read(pty_master, rx_buf + rx_len, sizeof rx_buf - rx_len);
        if (n <= 0) break;  /* EAGAIN, or EIO while no client: nothing to read */
        rx_len += (size_t)n;
    }
}

static void pty_write(void) {
    size_t off = 0;
    while (off < tx_len) {
        ssize_t n = write(pty_master, tx_buf + off, tx_len - off);
        if (n <= 0) break;
        off += (size_t)n;
    }
    if (off < tx_len && tx_len > sizeof tx_buf / 2) {
        /* nobody reads: drop the oldest bytes, as a real port would */
        tx_dropped += tx_len - off;
        off = tx_len;
    }
    memmove(tx_buf, tx_buf + off, tx_len - off);
    tx_len -= off;
}

static void open_pty(void) {
    int pty_slave;
    if (openpty(&pty_master, &pty_slave, NULL, NULL, NULL) < 0) {
        perror("fgsim: openpty");
        exit(1);
    }
    struct termios t;
    tcgetattr(pty_slave, &t);
    cfmakeraw(&t);  /* no echo of the board's output back to it, no newline translation */
    cfsetispeed(&t, B115200);
    cfsetospeed(&t, B115200);
    tcsetattr(pty_slave, TCSANOW, &t);
    close(pty_slave);  /* from now on POLLHUP on the master means no client has the port open */
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
}

/* ---- time --------------------------------------------------------------------------------------- */
static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static uint64_t wall_start, wall_ref, cycle_ref;
static uint64_t now_ns(void);
static unsigned lag_events;

static uint64_t sim_ns(uint64_t cycles) { return (uint64_t)((double)cycles * 1e9 / avr->frequency); }

static void mcu_reset(uint64_t hold_ns) {
    avr_reset(avr);
    uart_xon = 1;
    rx_len = 0;
    tx_len = 0;
    for (int k = 0; k < N_AXES; k++) step_level[k] = 0;
    boot_until = now_ns() + hold_ns;
}

/* Track whether a client has the pty open; reset the MCU when one opens it. */
static void watch_client(void) {
    if (pty_master < 0) {  /* unplugged */
        client_open = 0;
        tx_len = 0;
        return;
    }
    struct pollfd m = {pty_master, POLLIN, 0};
    poll(&m, 1, 0);
    int open_now = !(m.revents & POLLHUP);
    if (open_now && !client_open && reset_on_open) mcu_reset((uint64_t)boot_ms * 1000000u);
    if (!open_now) tx_len = 0;
    client_open = open_now;
}

/* ---- control channel ---------------------------------------------------------------------------- */
static char ctl_line[256];
static size_t ctl_len;
static int quitting;

static void reply(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vfprintf(ctl, fmt, ap);
    va_end(ap);
    fputc('\n', ctl);
    if (fflush(ctl) != 0) quitting = 1;
}

static void control(char *cmd) {
    int ch, mv;
    if (sscanf(cmd, "adc %d %d", &ch, &mv) == 2) {
        if (ch < 0 || ch > 7 || mv < 0 || mv > 5500) return reply("err adc <0..7> <0..5500 mV>");
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), (uint32_t)mv);
        return reply("ok");
    }
    if (!strcmp(cmd, "steps?"))
        return reply("steps %" PRId64 " %" PRId64 " %" PRId64, step_count[0], step_count[1], step_count[2]);
    if (!strcmp(cmd, "clock?"))
        return reply("clock %" PRIu64 " %" PRIu64, (uint64_t)avr->cycle, sim_ns(avr->cycle) / 1000);
    if (!strcmp(cmd, "speed?")) {
        double wall = (double)(now_ns() - wall_start);
        return reply("speed %.4f %u", wall > 0 ? (double)sim_ns(avr->cycle) / wall : 0.0, lag_events);
    }
    if (!strcmp(cmd, "reset")) {
        mcu_reset(0);
        return reply("ok");
    }
    if (!strcmp(cmd, "unplug")) {  /* the USB cable pulled: the port disappears */
        if (pty_master >= 0) close(pty_master);
        pty_master = -1;
        client_open = 0;
        rx_len = tx_len = 0;
        return reply("ok");
    }
    if (!strcmp(cmd, "replug")) {  /* plugged back in: a new port (a new path, as a pty gets) */
        if (pty_master < 0) open_pty();
        return reply("pty %s", ptsname(pty_master));
    }
    if (!strcmp(cmd, "quit")) {
        quitting = 1;
        return reply("bye");
    }
    if (cmd[0] == '\0') return;
    reply("err unknown command: %s", cmd);
}

static void control_read(void) {
    char buf[256];
    ssize_t n = read(STDIN_FILENO, buf, sizeof buf);
    if (n == 0) quitting = 1;  /* parent gone */
    for (ssize_t i = 0; i < n; i++) {
        char c = buf[i];
        if (c == '\n') {
            ctl_line[ctl_len] = '\0';
            if (ctl_len && ctl_line[ctl_len - 1] == '\r') ctl_line[ctl_len - 1] = '\0';
            control(ctl_line);
            ctl_len = 0;
        } else if (ctl_len < sizeof ctl_line - 1) {
            ctl_line[ctl_len++] = c;
        }
    }
}

/* ---- main --------------------------------------------------------------------------------------- */
static void logger(avr_t *a, const int level, const char *fmt, va_list ap) {
    if (level > (a ? a->log : LOG_WARNING)) return;
    vfprintf(stderr, fmt, ap);
}

static void usage(void) {
    fprintf(stderr, "usage: fgsim [--freq HZ] [--boot-ms MS] [--no-reset-on-open] firmware.elf\n");
    exit(2);
}

int main(int argc, char **argv) {
    uint32_t freq = 16000000;
    const char *elf = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--freq") && i + 1 < argc) freq = (uint32_t)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--boot-ms") && i + 1 < argc) boot_ms = (unsigned)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--no-reset-on-open")) reset_on_open = 0;
        else if (argv[i][0] == '-') usage();
        else elf = argv[i];
    }
    if (!elf || !freq) usage();

    /* control replies on the real stdout; anything else that prints goes to stderr */
    int ctl_fd = dup(STDOUT_FILENO);
    dup2(STDERR_FILENO, STDOUT_FILENO);
    ctl = fdopen(ctl_fd, "w");
    signal(SIGPIPE, SIG_IGN);
    avr_global_logger_set(logger);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "fgsim: cannot read firmware %s\n", elf);
        return 1;
    }
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = freq;
    fw.vcc = fw.avcc = fw.aref = 5000;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "fgsim: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr->log = LOG_WARNING;
    avr_load_firmware(avr, &fw);
    avr->frequency = freq;

    /* UART0: no console echo, no polling sleeps (they would distort emulated time) */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), xoff_hook, NULL);

    for (int k = 0; k < N_AXES; k++) {
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(STEP_PORT[k]), STEP_PIN[k]), step_hook,
                                (void *)(intptr_t)k);
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(DIR_PORT[k]), DIR_PIN[k]), dir_hook,
                                (void *)(intptr_t)k);
    }
    /* sensors start at 0 V (IR out of range, 0 degC) */
    for (int ch = 0; ch < 2; ch++) avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), 0);

    open_pty();
    fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
    reply("pty %s", ptsname(pty_master));

    const uint64_t slice = (uint64_t)freq / 1000000u * SLICE_US;
    wall_start = wall_ref = now_ns();
    cycle_ref = avr->cycle;
    int state = cpu_Running;
    while (!quitting) {
        if (boot_until && now_ns() < boot_until) {  /* held in reset: time passes, nothing runs */
            struct pollfd in = {STDIN_FILENO, POLLIN, 0};
            struct timespec ts = {0, SLICE_US * 1000};
            if (ppoll(&in, 1, &ts, NULL) > 0) control_read();
            watch_client();
            pty_read();
            rx_len = 0;  /* bytes sent to a board in its bootloader are lost */
            continue;
        }
        if (boot_until) {  /* out of reset: emulated time restarts against the wall clock */
            boot_until = 0;
            wall_ref = now_ns();
            cycle_ref = avr->cycle;
        }
        avr_cycle_count_t end = avr->cycle + slice;
        while (avr->cycle < end) {
            state = avr_run(avr);
            if (state == cpu_Done || state == cpu_Crashed) break;
        }
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "fgsim: the firmware %s\n", state == cpu_Done ? "stopped" : "crashed");
            reply("halted");
            return 3;
        }
        watch_client();
        if (client_open) pty_write();

        /* throttle: sleep until the wall clock reaches the emulated clock, waking early on input */
        uint64_t target = wall_ref + sim_ns(avr->cycle - cycle_ref);
        uint64_t now = now_ns();
        if (now > target + MAX_LAG_NS) {  /* host too slow: let emulated time slip */
            wall_ref = now;
            cycle_ref = avr->cycle;
            lag_events++;
            target = now;
        }
        struct pollfd fds[2] = {{STDIN_FILENO, POLLIN, 0}, {pty_master, POLLIN, 0}};
        struct timespec ts = {0, 0};
        if (target > now) {
            ts.tv_sec = (time_t)((target - now) / 1000000000u);
            ts.tv_nsec = (long)((target - now) % 1000000000u);
        }
        int n = ppoll(fds, client_open ? 2 : 1, &ts, NULL);
        if (n > 0) {
            if (fds[0].revents & (POLLIN | POLLHUP)) control_read();
            if (client_open && (fds[1].revents & POLLIN)) pty_read();
        }
        feed_uart();
    }
    return 0;
}
