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
 *   thermo <object> <ambient>    the MLX90614's Tobj1 and Ta, centi-degC -> ok
 *   thermo-fault <what>          pec | nack | error | hang | off        -> ok
 *   thermo?                      the thermometer part's state          -> thermo <object> <ambient> <fault> <reads> <last read us>
 *   thermo-frame?                the last read word's bytes on the bus -> frame <6 hex bytes> (frame - before any)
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
 *
 * The end effector's thermometer is an emulated MLX90614 on simavr's TWI (see "MLX90614" below): a slave
 * part on the TWI's IRQs, answering SMBus "read word" at address 0x5A with the PEC, plus a bus timing fix
 * (simavr 1.6 completes every TWI step after 9 us whatever the bit rate; here each takes its time at the
 * SCL rate the firmware set in TWBR/TWPS).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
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
#include <avr_twi.h>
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

/* ---- MLX90614 on the TWI bus -------------------------------------------------------------------- */
/*
 * The Melexis MLX90614 infrared thermometer as an SMBus slave on simavr's TWI. simavr's master sends the
 * part one message per bus event on TWI_IRQ_OUTPUT (avr_twi.h): TWI_COND_START with the address byte
 * (after a START or a repeated START), TWI_COND_WRITE with a byte the master sends, TWI_COND_READ when
 * the master clocks a byte in, TWI_COND_STOP. The part answers at once on TWI_IRQ_INPUT: TWI_COND_ACK
 * (data 1) to acknowledge an address or a byte (no answer is a NACK), TWI_COND_READ with the byte it
 * puts on the bus.
 *
 * What the part does (MLX90614 data sheet, SMBus "read word"):
 *     S  addr+W A  command A  Sr  addr+R A  LSB A  MSB A  PEC N  P
 * It acknowledges its address 0x5A (and 0x00, which every MLX90614 answers); the command selects RAM
 * (0x00..0x1F: 0x06 Ta, 0x07 Tobj1) or EEPROM (0x20..0x3F: only 0x0E, its SMBus address, is modelled;
 * the others read 0). It sends the word LSB first, then the PEC: CRC-8 (0x07, initial 0, MSB first) of
 * addr+W, command, addr+R, LSB, MSB, the address bytes as sent. Further bytes read 0xFF (a released bus).
 * Written data beyond the command (an EEPROM write word) is acknowledged and ignored.
 * Temperatures are words in 0.02 K (bit 15, the error flag, clear); `thermo` sets them in centi-degC,
 * rounded to the nearest 0.02 K and held within the word's 0..0x7FFF (-273.15..382.19 degC).
 *
 * Faults (`thermo-fault`): pec, bit 14 of every word read arrives flipped, so the PEC does not match (a
 * reader that took it anyway would be 327.68 K off); nack, the part acknowledges nothing (absent,
 * asleep); error, the linearised temperatures (0x06..0x08) come with bit 15, the part's error flag, set
 * and a right PEC; hang, the bus is held (SCL low): the TWI step under way never completes; off.
 */
#define MLX_ADDR 0x5A
#define MLX_RAM_TA 0x06
#define MLX_RAM_TOBJ1 0x07
enum { FAULT_OFF, FAULT_PEC, FAULT_NACK, FAULT_ERROR, FAULT_HANG, N_FAULTS };
static const char *const FAULT_NAME[N_FAULTS] = {"off", "pec", "nack", "error", "hang"};

static avr_twi_t *twi;     /* simavr's TWI module: its registers and its pending status timer */
static avr_irq_t *twi_in;  /* the part answers on this IRQ */

static struct {
    uint16_t ram[32];
    int fault;
    /* the transaction under way */
    int addressed;         /* the last address byte was ours (and acknowledged) */
    int reading;           /* addressed for reading */
    int have_command;
    uint8_t command;
    uint8_t frame[5];      /* addr+W, command, addr+R, LSB, MSB: what the PEC covers */
    int nframe;
    uint8_t out[3];        /* LSB, MSB, PEC as sent */
    int nread;             /* bytes the master clocked in since addr+R */
    /* bus time, from the START request (TWSTA) to the STOP request (TWSTO) */
    int in_transaction;
    uint64_t start_cycle;
    uint64_t reads;        /* read words that ended with the PEC read and a STOP */
    uint64_t last_cycles;  /* the last such read's bus time */
    uint8_t last_frame[6]; /* its bytes as on the bus: addr+W, command, addr+R, LSB, MSB, PEC */
} mlx;

static uint8_t smbus_pec(const uint8_t *b, int n) {
    uint8_t c = 0;
    while (n--) {
        c ^= *b++;
        for (int i = 0; i < 8; i++) c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x07) : (uint8_t)(c << 1);
    }
    return c;
}

static uint16_t mlx_raw(int centi_degc) {
    long raw = lround((centi_degc + 27315.0) / 2.0);
    return (uint16_t)(raw < 0 ? 0 : raw > 0x7FFF ? 0x7FFF : raw);
}

static int mlx_centi(uint16_t raw) { return 2 * (int)(raw & 0x7FFF) - 27315; }

static void mlx_forget(void) {  /* the transaction is over (STOP, TWI disabled, MCU reset) */
    mlx.addressed = mlx.reading = mlx.have_command = 0;
    mlx.nframe = mlx.nread = 0;
    mlx.in_transaction = 0;
}

static uint16_t mlx_word(uint8_t command) {
    if (command < 0x20) {
        uint16_t w = mlx.ram[command];
        if (mlx.fault == FAULT_ERROR && command >= 0x06 && command <= 0x08) w |= 0x8000;
        return w;
    }
    if (command < 0x40) return (command & 0x1F) == 0x0E ? MLX_ADDR : 0;  /* EEPROM: the SMBus address */
    return 0xFFFF;                                                        /* not modelled */
}

static void mlx_ack(uint8_t addr) { avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, addr, 1)); }

static void mlx_twi_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    uint8_t msg = v.u.twi.msg, addr = v.u.twi.addr, data = v.u.twi.data;
    if (msg & TWI_COND_STOP) {
        if (mlx.reading && mlx.nread >= 3 && mlx.in_transaction) {
            mlx.reads++;
            mlx.last_cycles = avr->cycle - mlx.start_cycle;
            memcpy(mlx.last_frame, mlx.frame, 3);
            memcpy(mlx.last_frame + 3, mlx.out, 3);
        }
        mlx_forget();
        return;
    }
    if (msg & TWI_COND_START) {  /* an address byte, after a START or a repeated START */
        mlx.addressed = 0;
        if (((addr >> 1) != MLX_ADDR && (addr >> 1) != 0) || mlx.fault == FAULT_NACK) return;  /* NACK */
        if (!(addr & 1)) {  /* addr+W: a new command */
            mlx.reading = mlx.have_command = 0;
            mlx.nframe = 0;
        } else {            /* addr+R: after the command, the word and its PEC */
            mlx.reading = 1;
            mlx.nread = 0;
            if (mlx.nframe != 2) mlx.nframe = 0;  /* a read without a command first: no frame to cover */
        }
        if (mlx.nframe < 5) mlx.frame[mlx.nframe++] = addr;
        if (mlx.reading) {
            uint16_t w = mlx.have_command ? mlx_word(mlx.command) : 0xFFFF;
            mlx.frame[3] = (uint8_t)(w & 0xFF);
            mlx.frame[4] = (uint8_t)(w >> 8);
            mlx.out[0] = mlx.frame[3];
            mlx.out[1] = mlx.frame[4];
            mlx.out[2] = smbus_pec(mlx.frame, 5);
            if (mlx.fault == FAULT_PEC) mlx.out[1] ^= 0x40;  /* a flipped bit on the wire, after the PEC */
        }
        mlx.addressed = 1;
        return mlx_ack(addr);
    }
    if (!mlx.addressed) return;
    if ((msg & TWI_COND_WRITE) && !mlx.reading) {
        if (!mlx.have_command) {
            mlx.command = data;
            mlx.have_command = 1;
            if (mlx.nframe < 5) mlx.frame[mlx.nframe++] = data;
        }
        return mlx_ack(addr);
    }
    if ((msg & TWI_COND_READ) && mlx.reading) {
        uint8_t b = mlx.nread < 3 ? mlx.out[mlx.nread] : 0xFF;
        mlx.nread++;
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_READ, addr, b));
    }
}

/*
 * Bus timing. simavr 1.6 sets the TWI status of every step (START, a byte with its ACK) after a fixed
 * 0 or 9 us, whatever the bit rate (its avr_twi.c: "it cheats and uses one twi cycle == one usec"; a
 * later simavr derives it from TWBR). After each write of TWCR, once simavr's own handler has scheduled
 * the status (the TWI's only cycle timer, found by its parameter), this moves it to when the bus would
 * be done: one SCL period for a START or repeated START, nine (8 bits and the ACK) for a byte, the SCL
 * period being (16 + 2 TWBR 4^TWPS) CPU cycles (ATmega328P data sheet 21.5.2): 10 us at 100 kHz.
 * The STOP is not delayed (simavr clears TWSTO at once). With the fault `hang` the status is cancelled
 * instead: the step never completes, as on a bus whose SCL a part holds low.
 */
static uint8_t twcr_last;
static avr_cycle_count_t twi_status_when;  /* when this code last scheduled the TWI's status */

static void twi_bus_timing(void) {
    avr_cycle_timer_slot_p t = avr->cycle_timers.timer;
    while (t && t->param != (void *)twi) t = t->next;
    if (!t || t->when == twi_status_when) return;  /* no status pending, or the one already timed */
    avr_cycle_timer_t status_timer = t->timer;
    if (mlx.fault == FAULT_HANG) {
        avr_cycle_timer_cancel(avr, status_timer, twi);
        return;
    }
    uint32_t scl = 16u + 2u * avr->data[twi->r_twbr] * (1u << (2 * avr_regbit_get(avr, twi->twps)));
    uint8_t next = twi->next_twstate;
    avr_cycle_count_t when = (next == 0x08 || next == 0x10) ? scl : 9u * scl;  /* START, REP START : byte */
    avr_cycle_timer_register(avr, when, status_timer, twi);
    twi_status_when = avr->cycle + when;
}

/* Every write of TWCR, after simavr's TWI handler: the bus time of a read, and the bus timing above. */
static void twcr_hook(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)a;
    (void)addr;
    (void)param;
    int en = (v >> twi->twen.bit) & 1;
    int sta = (v >> twi->twsta.bit) & 1, sta_before = (twcr_last >> twi->twsta.bit) & 1;
    twcr_last = v;
    if (!en) {
        mlx_forget();  /* TWI off: whatever was on the bus is abandoned */
    } else if (sta && !sta_before && !mlx.in_transaction) {
        mlx.in_transaction = 1;
        mlx.start_cycle = avr->cycle;
    }
    twi_bus_timing();
}

static int mlx_attach(void) {
    for (avr_io_t *port = avr->io_port; port; port = port->next)
        if (port->kind && !strcmp(port->kind, "twi")) twi = (avr_twi_t *)port;
    if (!twi) return -1;
    twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_t *out = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT);
    if (!twi_in || !out) return -1;
    avr_irq_register_notify(out, mlx_twi_hook, NULL);
    avr_register_io_write(avr, twi->r_twcr, twcr_hook, NULL);
    mlx.ram[MLX_RAM_TA] = mlx.ram[MLX_RAM_TOBJ1] = mlx_raw(2501);  /* 25.01 degC until told otherwise */
    return 0;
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
    mlx_forget();          /* the MCU's TWI starts afresh (the part keeps its temperatures and fault) */
    twcr_last = 0;
    twi_status_when = 0;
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
    int obj, amb;
    char what[16];
    if (sscanf(cmd, "thermo %d %d", &obj, &amb) == 2) {
        mlx.ram[MLX_RAM_TOBJ1] = mlx_raw(obj);
        mlx.ram[MLX_RAM_TA] = mlx_raw(amb);
        return reply("ok");
    }
    if (sscanf(cmd, "thermo-fault %15s", what) == 1) {
        for (int f = 0; f < N_FAULTS; f++)
            if (!strcmp(what, FAULT_NAME[f])) {
                mlx.fault = f;
                return reply("ok");
            }
        return reply("err thermo-fault pec|nack|error|hang|off");
    }
    if (!strcmp(cmd, "thermo?"))
        return reply("thermo %d %d %s %" PRIu64 " %" PRIu64, mlx_centi(mlx.ram[MLX_RAM_TOBJ1]),
                     mlx_centi(mlx.ram[MLX_RAM_TA]), FAULT_NAME[mlx.fault], mlx.reads, sim_ns(mlx.last_cycles) / 1000);
    if (!strcmp(cmd, "thermo-frame?")) {
        const uint8_t *f = mlx.last_frame;
        if (!mlx.reads) return reply("frame -");
        return reply("frame %02X %02X %02X %02X %02X %02X", f[0], f[1], f[2], f[3], f[4], f[5]);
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
    /* analog sensors start at 0 V (IR out of range) */
    for (int ch = 0; ch < 2; ch++) avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), 0);
    if (mlx_attach() != 0) {
        fprintf(stderr, "fgsim: simavr's atmega328p has no TWI to put the thermometer on\n");
        return 1;
    }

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
