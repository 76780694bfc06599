// flowgraph-fw: three tendon-winder steppers, an IR distance sensor and an infrared thermometer (MLX90614
// on the I2C bus) on an Arduino Uno, driven over the serial protocol in ../PROTOCOL.md (version 2).
//
// Safety (PROTOCOL.md, "Positions"): after a reset the step counters restart at 0 but the axes have not
// moved, so the board does not know where they are. Until the host says so (A: set positions, or Z:
// declare them zero; both only at rest) every target is refused with err 9, so a host that re-sends its
// last absolute target after a reconnect cannot drive the axes the whole distance again. The boot id
// (a counter in EEPROM, +1 at every start) in the banner and the handshake tells the host a reset happened.
//
// Structure (grbl's rule: interrupts only move bits, the main loop does the work):
// - Timer1 compare ISR at STEP_HZ: one phase accumulator per axis (a DDA). Each tick it lowers the STEP
//   pins raised on the previous tick, adds each axis's increment to its accumulator, and on a carry
//   raises STEP and moves the position by one step. It never steps past the target while approaching
//   it. The interrupt is only enabled while some axis moves.
// - The main loop reads serial bytes as they arrive (immediate `?` and `!`, otherwise line assembly),
//   and every UPDATE_US recomputes each axis's velocity: the velocity that still lets the axis stop
//   at its target with the axis's acceleration, capped by its maximum speed, approached by at most
//   accel * dt per update. That is a trapezoidal (or triangular) profile that replans from the current
//   state whenever the target changes, so the latest target wins without a jump in velocity.
// - The thermometer is read every THERMO_PERIOD_MS by the TWI interrupt (mlx90614.cpp); the main loop
//   only starts a read and takes its result, so a slow or hung bus never holds up motion or serial.

#include <avr/eeprom.h>
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mlx90614.h"
#include "motion.h"

// ---- identity --------------------------------------------------------------------------------------
#define FW_NAME "flowgraph-fw"
#define FW_VERSION "2.0.0"
#define PROTOCOL_VERSION 2
#define LEGACY_VERSION 1     // XOR-framed: a version 1 host's handshake is answered in it (err 7)
#define BAUD 115200UL

// ---- protocol limits -------------------------------------------------------------------------------
#define LINE_MAX 63          // bytes including the '\n'
#define WATCHDOG_DEFAULT_MS 1000UL
#define UPDATE_US 1000UL     // velocity update period

// error codes (PROTOCOL.md)
#define E_CHECKSUM 1
#define E_UNKNOWN 2
#define E_ARGS 3
#define E_TOO_LONG 4
#define E_NO_HANDSHAKE 5
#define E_ESTOP 6
#define E_VERSION 7
#define E_MOVING 8           // A or Z while an axis moves
#define E_POSITIONS 9        // T while the positions are unknown (since the start: send A or Z)

// report flags
#define F_MOVING 1
#define F_WATCHDOG 2
#define F_ESTOP 4
#define F_CLAMPED 8
#define F_KNOWN 16           // the positions are known (set by A or Z since the start)
#define F_THERMO 32          // thermometer fault: its last read failed (or none yet), the temperature is the last good one

// the boot counter's EEPROM cell (a fresh chip reads 0xFFFF, so its first boot id is 0)
#define EEPROM_BOOT_ID ((uint16_t *)0)

// ---- sensors ---------------------------------------------------------------------------------------
#define PIN_IR A0
#define ADC_REF_MV 5000.0f   // AVCC reference (analogReference(DEFAULT))
#define ADC_FULL 1024.0f     // 10-bit ADC: V = code * Vref / 1024 (ATmega328P datasheet 24.7)
#define IR_K_CM 27.86f       // Sharp GP2Y0A21: d[cm] = 27.86 * V^-1.15
#define IR_EXP -1.15f
#define IR_V_MIN 0.4f
#define IR_V_MAX 3.1f
#define ADC_SAMPLES 4        // averaged per report
#define THERMO_PERIOD_MS 50UL  // MLX90614 object temperature read this often (SMBus read word, ~0.55 ms of bus)
#define THERMO_FIRST_MS 250UL  // first read this long after the start: the part's RAM is valid 0.25 s after power-on

// ---- state -----------------------------------------------------------------------------------------
static bool handshaken = false;
static bool estop = false;
static bool watchdog_tripped = false;
static bool clamped_since_report = false;
static bool positions_known = false;                // A or Z since the start
static uint16_t boot_id = 0;
static uint32_t watchdog_ms = WATCHDOG_DEFAULT_MS;  // 0 = off
static uint32_t last_rx_ms = 0;
static bool watchdog_armed = false;                 // re-armed by every received byte
static uint32_t report_ms = 0;                      // 0 = off
static uint32_t last_report_ms = 0;
static uint32_t last_update_us = 0;
static int32_t temperature_cdeg = 0;                // the last good object temperature, centi-degC
static bool thermo_fault = true;                    // the last read failed, or none succeeded yet
static uint32_t thermo_due_ms = THERMO_FIRST_MS;    // next read

static char line[LINE_MAX + 1];
static uint8_t line_len = 0;
static bool line_overflow = false;
static bool line_bad = false;   // a byte outside printable ASCII inside the line (a NUL from a break, noise)

// ---- output ----------------------------------------------------------------------------------------
// One outgoing line is assembled here, then sent with its checksum.
static char out[80];
static uint8_t out_len = 0;

static void out_begin() { out_len = 0; }

static void out_str(const char *s) {
    while (*s && out_len < sizeof(out) - 5) out[out_len++] = *s++;
}

static void out_long(int32_t v) {
    char buf[12];
    ltoa(v, buf, 10);
    out_str(buf);
}

static void out_sp_long(int32_t v) {
    out_str(" ");
    out_long(v);
}

static const char HEX_DIGITS[] = "0123456789ABCDEF";

// CRC-8, polynomial 0x07, initial 0x00, MSB first, no final XOR (CRC-8/SMBUS; "123456789" gives 0xF4).
// Bitwise: 8 shifts a byte, ~30 us for a full line at 16 MHz, no 256-byte table in the Uno's 2 KB of RAM.
static uint8_t crc8(const char *s, uint8_t n) {
    uint8_t c = 0;
    while (n--) {
        c ^= (uint8_t)*s++;
        for (uint8_t b = 0; b < 8; b++) c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x07) : (uint8_t)(c << 1);
    }
    return c;
}

// The version 1 checksum (XOR), only to recognise a version 1 host's handshake.
static uint8_t xor8(const char *s, uint8_t n) {
    uint8_t x = 0;
    while (n--) x ^= (uint8_t)*s++;
    return x;
}

static void out_send_framed(uint8_t check) {
    out[out_len++] = '*';
    out[out_len++] = HEX_DIGITS[check >> 4];
    out[out_len++] = HEX_DIGITS[check & 15];
    out[out_len++] = '\n';
    Serial.write((const uint8_t *)out, out_len);
}

static void out_send() { out_send_framed(crc8(out, out_len)); }

static void reply_ok_begin(int32_t seq) {
    out_begin();
    out_str("ok");
    out_sp_long(seq);
}

static void reply_err(int32_t seq, uint8_t code) {
    out_begin();
    out_str("err ");
    if (seq < 0) out_str("-");
    else out_long(seq);
    out_sp_long(code);
    out_send();
}

static void send_banner() {
    out_begin();
    out_str("# " FW_NAME " " FW_VERSION);
    out_sp_long(PROTOCOL_VERSION);
    out_sp_long(N_AXES);
    out_sp_long(boot_id);
    out_send();
}

// ---- sensors ---------------------------------------------------------------------------------------
static float read_mv(uint8_t pin) {
    uint16_t sum = 0;
    for (uint8_t i = 0; i < ADC_SAMPLES; i++) sum += analogRead(pin);
    return (float)sum * (ADC_REF_MV / ADC_FULL / ADC_SAMPLES);
}

// Distance in whole millimetres from the IR sensor's output voltage, 0 when out of range.
static int32_t ir_distance_mm(float mv) {
    float v = mv * 0.001f;
    if (v < IR_V_MIN || v > IR_V_MAX) return 0;
    return (int32_t)(10.0f * IR_K_CM * pow(v, IR_EXP) + 0.5f);
}

// The thermometer: take a finished read (a failed one keeps the last good value and sets F_THERMO), start
// the next when due. Never waits: mlx90614.cpp runs the bus from its interrupt and times a read out.
static void thermo_service() {
    uint16_t raw;
    uint8_t r = mlx_poll(&raw);
    if (r == MLX_OK) {
        temperature_cdeg = mlx_centi_celsius(raw);
        thermo_fault = false;
    } else if (r != MLX_IDLE && r != MLX_BUSY) {
        thermo_fault = true;  // NACK, bus error, timeout, PEC mismatch or the part's error flag
    }
    uint32_t now = millis();
    if (r != MLX_BUSY && (int32_t)(now - thermo_due_ms) >= 0) {
        thermo_due_ms = now + THERMO_PERIOD_MS;
        mlx_start(MLX_RAM_TOBJ1);
    }
}

static uint8_t flags() {
    uint8_t f = 0;
    if (motion_moving()) f |= F_MOVING;
    if (watchdog_tripped) f |= F_WATCHDOG;
    if (estop) f |= F_ESTOP;
    if (clamped_since_report) f |= F_CLAMPED;
    if (positions_known) f |= F_KNOWN;
    if (thermo_fault) f |= F_THERMO;
    return f;
}

static void send_report() {
    int32_t p[N_AXES];
    motion_positions(p);
    int32_t dist = ir_distance_mm(read_mv(PIN_IR));
    out_begin();
    out_str("r");
    out_sp_long((int32_t)millis());
    for (uint8_t k = 0; k < N_AXES; k++) out_sp_long(p[k]);
    out_sp_long(dist);
    out_sp_long(temperature_cdeg);
    out_sp_long(flags());
    out_send();
    clamped_since_report = false;
}

static void send_status() {
    int32_t p[N_AXES], t[N_AXES];
    motion_positions(p);
    motion_targets(t);
    out_begin();
    out_str("s");
    out_sp_long((int32_t)millis());
    for (uint8_t k = 0; k < N_AXES; k++) out_sp_long(p[k]);
    for (uint8_t k = 0; k < N_AXES; k++) out_sp_long(t[k]);
    out_sp_long(flags());
    out_send();
}

static void send_event(const char *what) {
    out_begin();
    out_str("e ");
    out_str(what);
    out_send();
}

// ---- parsing ---------------------------------------------------------------------------------------
static int8_t hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

// Parse a signed decimal int32 at *p, ending at ' ' or NUL; advance *p. False when malformed.
static bool parse_long(const char **p, int32_t *value) {
    const char *s = *p;
    bool neg = false;
    if (*s == '-') { neg = true; s++; }
    if (*s < '0' || *s > '9') return false;
    uint32_t v = 0;
    const uint32_t limit = neg ? 0x80000000UL : 0x7FFFFFFFUL;
    while (*s >= '0' && *s <= '9') {
        uint8_t d = *s - '0';
        if (v > (limit - d) / 10) return false;
        v = v * 10 + d;
        s++;
    }
    if (*s != ' ' && *s != '\0') return false;
    *value = neg ? (int32_t)(0 - v) : (int32_t)v;
    *p = s;
    return true;
}

// The sequence number at the start of a line, or -1 when none can be read.
static int32_t leading_seq(const char *s) {
    int32_t seq;
    const char *p = s;
    if (*p == '-') return -1;
    if (!parse_long(&p, &seq)) {
        // the number may be followed by '*' on a truncated line: accept digits up to any non-digit
        int32_t v = 0;
        uint8_t n = 0;
        while (*s >= '0' && *s <= '9' && n < 5) { v = v * 10 + (*s - '0'); s++; n++; }
        return (n > 0 && n <= 4 && (*s == ' ' || *s == '*')) ? v : -1;
    }
    return (seq >= 0 && seq <= 9999 && p - s <= 4) ? seq : -1;
}

static bool in_range(int32_t v, int32_t lo, int32_t hi) { return v >= lo && v <= hi; }

// ---- commands --------------------------------------------------------------------------------------
static void execute(int32_t seq, char letter, const int32_t *a, uint8_t n) {
    if (letter == 'H') {
        if (n != 1) return reply_err(seq, E_ARGS);
        if (a[0] != PROTOCOL_VERSION) return reply_err(seq, E_VERSION);
        handshaken = true;
        reply_ok_begin(seq);
        out_str(" " FW_NAME " " FW_VERSION);
        out_sp_long(PROTOCOL_VERSION);
        out_sp_long(N_AXES);
        out_sp_long(boot_id);
        out_sp_long(positions_known ? 1 : 0);
        return out_send();
    }
    if (!strchr("TSRWLZAPX", letter)) return reply_err(seq, E_UNKNOWN);
    if (!handshaken) return reply_err(seq, E_NO_HANDSHAKE);
    switch (letter) {
    case 'T': {
        if (n != N_AXES) return reply_err(seq, E_ARGS);
        if (estop) return reply_err(seq, E_ESTOP);
        if (!positions_known) return reply_err(seq, E_POSITIONS);
        uint8_t mask = motion_set_targets(a);
        if (mask) clamped_since_report = true;
        watchdog_tripped = false;
        // echo what was accepted (clamped): the host compares it with what it sent
        int32_t t[N_AXES];
        motion_targets(t);
        reply_ok_begin(seq);
        out_sp_long(mask);
        for (uint8_t k = 0; k < N_AXES; k++) out_sp_long(t[k]);
        return out_send();
    }
    case 'S':
        if (n != 0) return reply_err(seq, E_ARGS);
        motion_stop();
        break;
    case 'R':
        if (n != 1 || !(a[0] == 0 || in_range(a[0], 10, 10000))) return reply_err(seq, E_ARGS);
        report_ms = (uint32_t)a[0];
        last_report_ms = millis() - report_ms;  // first report right away
        break;
    case 'W':
        if (n != 1 || !(a[0] == 0 || in_range(a[0], 50, 60000))) return reply_err(seq, E_ARGS);
        watchdog_ms = (uint32_t)a[0];
        break;
    case 'L': {
        if (n != 5 || !in_range(a[0], 0, N_AXES - 1) || a[1] > a[2] || !in_range(a[3], 1, MAX_SPEED) ||
            !in_range(a[4], 1, MAX_ACCEL))
            return reply_err(seq, E_ARGS);
        if (motion_set_limits((uint8_t)a[0], a[1], a[2], a[3], a[4])) clamped_since_report = true;
        break;
    }
    case 'Z': {
        if (n != 0) return reply_err(seq, E_ARGS);
        const int32_t zero[N_AXES] = {0, 0, 0};
        if (!motion_set_positions(zero)) return reply_err(seq, E_MOVING);
        positions_known = true;
        break;
    }
    case 'A':
        if (n != N_AXES) return reply_err(seq, E_ARGS);
        if (!motion_set_positions(a)) return reply_err(seq, E_MOVING);
        positions_known = true;
        break;
    case 'P':
        if (n != 0) return reply_err(seq, E_ARGS);
        break;
    case 'X':
        if (n != 0) return reply_err(seq, E_ARGS);
        estop = false;
        break;
    }
    // echo the arguments (R, W, L, A): a line that lost a byte can pass the CRC (about 1 in 256), the echo cannot
    reply_ok_begin(seq);
    for (uint8_t i = 0; i < n; i++) out_sp_long(a[i]);
    out_send();
}

// A version 1 host's "<seq> H <n>" (its checksum the XOR): answer err 7 in its framing, so that it reports
// a version mismatch instead of retrying checksum errors.
static bool legacy_handshake(const char *body, uint8_t n, uint8_t want) {
    if (xor8(body, n) != want) return false;
    const char *p = body;
    int32_t seq, version;
    if (*p == '-' || !parse_long(&p, &seq) || seq > 9999 || p - body > 4) return false;
    if (p[0] != ' ' || p[1] != 'H' || p[2] != ' ') return false;
    p += 3;
    if (!parse_long(&p, &version) || *p != '\0') return false;
    out_begin();
    out_str("err");
    out_sp_long(seq);
    out_sp_long(E_VERSION);
    out_send_framed(xor8(out, out_len));
    return true;
}

// Handle one complete line (without '\n' and '\r').
static void handle_line() {
    line[line_len] = '\0';
    if (line_overflow) return reply_err(leading_seq(line), E_TOO_LONG);
    if (line_bad) return reply_err(leading_seq(line), E_CHECKSUM);
    char *star = strrchr(line, '*');
    if (!star || star[1] == '\0' || star[2] == '\0' || star[3] != '\0' || hex_value(star[1]) < 0 ||
        hex_value(star[2]) < 0)
        return reply_err(leading_seq(line), E_CHECKSUM);
    uint8_t want = (uint8_t)(hex_value(star[1]) << 4 | hex_value(star[2]));
    uint8_t body_len = (uint8_t)(star - line);
    uint8_t crc = crc8(line, body_len);
    *star = '\0';
    if (crc != want) {
        if (legacy_handshake(line, body_len, want)) return;
        return reply_err(leading_seq(line), E_CHECKSUM);
    }

    // <seq> <letter> [args]
    const char *p = line;
    int32_t seq;
    if (*p == '-' || !parse_long(&p, &seq) || seq > 9999 || p - line > 4) return reply_err(-1, E_ARGS);
    if (*p != ' ' || p[1] == '\0' || (p[2] != ' ' && p[2] != '\0')) return reply_err(seq, E_ARGS);
    char letter = p[1];
    p += 2;
    int32_t args[5];
    uint8_t n = 0;
    while (*p == ' ') {
        p++;
        if (n == 5) return reply_err(seq, E_ARGS);
        if (!parse_long(&p, &args[n])) return reply_err(seq, E_ARGS);
        n++;
    }
    if (*p != '\0') return reply_err(seq, E_ARGS);
    execute(seq, letter, args, n);
}

static void handle_byte(uint8_t c) {
    last_rx_ms = millis();
    watchdog_armed = true;
    if (c == '?') return send_status();
    if (c == '!') {
        motion_halt();
        estop = true;
        return send_event("estop");
    }
    if (c == '\n') {
        if (line_len > 0 || line_overflow || line_bad) handle_line();
        line_len = 0;
        line_overflow = false;
        line_bad = false;
        return;
    }
    if (c == '\r') return;
    if (line_len == 0 && !line_overflow && (c < 0x20 || c > 0x7E || c == ' ')) return;  // noise between lines
    if (c < 0x20 || c > 0x7E) {  // inside a line: no sender puts it there, the CRC may miss it (1 in 128)
        line_bad = true;
        return;
    }
    if (line_len < LINE_MAX - 1) line[line_len++] = (char)c;
    else line_overflow = true;  // keep the first bytes for the seq number
}

// ---- main ------------------------------------------------------------------------------------------
void setup() {
    // a new boot id at every start: the host tells a reset from a reconnect by it
    boot_id = (uint16_t)(eeprom_read_word(EEPROM_BOOT_ID) + 1);
    eeprom_update_word(EEPROM_BOOT_ID, boot_id);
    motion_init();
    mlx_init();
    Serial.begin(BAUD);
    last_rx_ms = millis();
    last_update_us = micros();
    send_banner();
}

void loop() {
    while (Serial.available() > 0) handle_byte((uint8_t)Serial.read());

    uint32_t now_us = micros();
    if (now_us - last_update_us >= UPDATE_US) {
        uint32_t dt_us = now_us - last_update_us;
        last_update_us = now_us;
        motion_update(dt_us > 20000UL ? 0.02f : dt_us * 1e-6f);
    }
    thermo_service();

    uint32_t now = millis();
    if (handshaken && watchdog_ms && watchdog_armed && now - last_rx_ms >= watchdog_ms) {
        watchdog_armed = false;  // once per silence
        watchdog_tripped = true;
        motion_stop();
        send_event("watchdog");
    }
    if (report_ms && now - last_report_ms >= report_ms) {
        last_report_ms += report_ms;
        if (now - last_report_ms >= report_ms) last_report_ms = now;  // fell behind: do not burst
        send_report();
    }

    // Idle until the next interrupt (Timer0 every 1.024 ms, a received byte, a step tick, a TWI event). The
    // cli/sei pair closes the race with a byte arriving between the check and the sleep: the
    // instruction after sei runs before any pending interrupt, so SLEEP wakes at once.
    cli();
    if (Serial.available() == 0) {
        set_sleep_mode(SLEEP_MODE_IDLE);
        sleep_enable();
        sei();
        sleep_cpu();
        sleep_disable();
    }
    sei();
}
