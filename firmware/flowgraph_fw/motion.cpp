// Step generation and velocity planning for three STEP/DIR axes.
//
// Pins (Arduino Uno; PROTOCOL.md): STEP D4/D6/D8, DIR D5/D7/D9, ENABLE D10 (active low).
// D4..D7 are PD4..PD7, D8..D10 are PB0..PB2, written directly as port bits so that the ISR stays
// short. DIR high means positive steps.
//
// Timer1 (CTC, prescaler 8) interrupts at STEP_HZ. Per axis the ISR adds `inc` (velocity as a
// fraction of a step per tick, times 2^32) to a 32-bit phase accumulator and steps on each carry,
// which integrates the velocity exactly. While the axis approaches its target (`hold`), a step onto
// a position past the target is refused, so the axis lands on the target exactly however late the
// last velocity update was.
//
// motion_update() runs in the main loop about every millisecond. The planned velocity is
//     v* = sign(d) * min(vmax, sqrt(2 a |d|)),   d = target - position,
// the fastest speed that still stops at the target with acceleration a; the velocity moves toward
// v* by at most a*dt. On a new target the same rule replans from the current velocity: an axis
// moving away from its new target decelerates through zero and comes back.

#include <Arduino.h>
#include <math.h>
#include "motion.h"

struct Axis {
    volatile int32_t pos;       // steps, written by the ISR
    volatile int32_t target;    // steps
    volatile uint32_t inc;      // |v| / STEP_HZ * 2^32
    volatile int8_t dir;        // +1 / -1
    volatile bool hold;         // approaching: never step past the target
    uint32_t acc;               // phase accumulator (ISR only)
    float v;                    // signed velocity, steps/s (main loop only)
    int32_t lo, hi;             // travel limits
    float vmax, accel;
};

static Axis axes[N_AXES];

// STEP and DIR bits per axis.
static volatile uint8_t *const STEP_PORT[N_AXES] = {&PORTD, &PORTD, &PORTB};
static const uint8_t STEP_BIT[N_AXES] = {_BV(PD4), _BV(PD6), _BV(PB0)};
static volatile uint8_t *const DIR_PORT[N_AXES] = {&PORTD, &PORTD, &PORTB};
static const uint8_t DIR_BIT[N_AXES] = {_BV(PD5), _BV(PD7), _BV(PB1)};
#define STEP_MASK_D (_BV(PD4) | _BV(PD6))
#define STEP_MASK_B (_BV(PB0))
#define ENABLE_BIT _BV(PB2)

static inline bool step_due(Axis &a) {
    if (a.inc == 0) return false;
    uint32_t before = a.acc;
    a.acc += a.inc;
    if (a.acc >= before) return false;  // no carry
    if (a.hold && a.pos == a.target) return false;
    a.pos += a.dir;
    return true;
}

ISR(TIMER1_COMPA_vect) {
    PORTD &= ~STEP_MASK_D;  // end the pulses started one tick ago
    PORTB &= ~STEP_MASK_B;
    uint8_t d = 0, b = 0;
    if (step_due(axes[0])) d |= _BV(PD4);
    if (step_due(axes[1])) d |= _BV(PD6);
    if (step_due(axes[2])) b |= _BV(PB0);
    PORTD |= d;
    PORTB |= b;
}

void motion_init() {
    for (uint8_t k = 0; k < N_AXES; k++) {
        Axis &a = axes[k];
        a.pos = a.target = 0;
        a.inc = 0;
        a.dir = 1;
        a.hold = true;
        a.acc = 0;
        a.v = 0;
        a.lo = -20000;
        a.hi = 20000;
        a.vmax = 4000;
        a.accel = 20000;
    }
    // outputs: STEP/DIR D4..D9, ENABLE D10; DIR high (positive), drivers enabled.
    DDRD |= _BV(PD4) | _BV(PD5) | _BV(PD6) | _BV(PD7);
    DDRB |= _BV(PB0) | _BV(PB1) | ENABLE_BIT;
    PORTD = (PORTD & ~STEP_MASK_D) | _BV(PD5) | _BV(PD7);
    PORTB = (PORTB & ~(STEP_MASK_B | ENABLE_BIT)) | _BV(PB1);
    // Timer1: CTC on OCR1A, prescaler 8 (2 MHz); the compare interrupt is enabled while moving.
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11);
    OCR1A = (uint16_t)(F_CPU / 8 / STEP_HZ - 1);
    TCNT1 = 0;
    TIMSK1 &= ~_BV(OCIE1A);
}

static int32_t clamp32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

void motion_update(float dt) {
    bool any = false;
    for (uint8_t k = 0; k < N_AXES; k++) {
        Axis &a = axes[k];
        noInterrupts();
        int32_t pos = a.pos, target = a.target;
        interrupts();
        int32_t d = target - pos;
        float dv = a.accel * dt;
        // arrival: at the target slowly enough to stop within one step
        float v_stop = sqrtf(2.0f * a.accel) + dv;
        if (d == 0 && fabsf(a.v) <= v_stop) {
            a.v = 0;
        } else {
            float ad = fabsf((float)d);
            float vp = sqrtf(2.0f * a.accel * ad);
            if (vp > a.vmax) vp = a.vmax;
            if (d < 0) vp = -vp;
            if (vp > a.v + dv) a.v += dv;
            else if (vp < a.v - dv) a.v -= dv;
            else a.v = vp;
        }
        float speed = fabsf(a.v);
        uint32_t inc = (uint32_t)(speed * (4294967296.0f / STEP_HZ));
        int8_t dir = a.v < 0 ? -1 : 1;
        // approaching when moving toward the target (or on it, slowly)
        bool hold = (d > 0 && dir > 0) || (d < 0 && dir < 0) || d == 0;
        if (d == 0 && speed > v_stop) hold = false;  // retargeted onto the current position at speed
        noInterrupts();
        if (dir != a.dir) {
            a.dir = dir;
            if (dir > 0) *DIR_PORT[k] |= DIR_BIT[k];
            else *DIR_PORT[k] &= ~DIR_BIT[k];
        }
        a.inc = inc;
        a.hold = hold;
        if (inc == 0) a.acc = 0;
        interrupts();
        if (inc) any = true;
    }
    noInterrupts();
    if (any) {
        TIMSK1 |= _BV(OCIE1A);
    } else if (TIMSK1 & _BV(OCIE1A)) {
        TIMSK1 &= ~_BV(OCIE1A);
        PORTD &= ~STEP_MASK_D;
        PORTB &= ~STEP_MASK_B;
    }
    interrupts();
}

uint8_t motion_set_targets(const int32_t *targets) {
    uint8_t mask = 0;
    for (uint8_t k = 0; k < N_AXES; k++) {
        int32_t t = clamp32(targets[k], axes[k].lo, axes[k].hi);
        if (t != targets[k]) mask |= 1 << k;
        noInterrupts();
        axes[k].target = t;
        interrupts();
    }
    return mask;
}

void motion_stop() {
    for (uint8_t k = 0; k < N_AXES; k++) {
        Axis &a = axes[k];
        noInterrupts();
        int32_t pos = a.pos;
        interrupts();
        // stopping distance v^2 / 2a, rounded up so the deceleration never exceeds a
        float s = a.v * a.v / (2.0f * a.accel);
        int32_t ds = (int32_t)ceilf(s);
        int32_t t = a.v > 0 ? pos + ds : (a.v < 0 ? pos - ds : pos);
        noInterrupts();
        a.target = t;
        interrupts();
    }
}

void motion_halt() {
    noInterrupts();
    TIMSK1 &= ~_BV(OCIE1A);
    PORTD &= ~STEP_MASK_D;
    PORTB &= ~STEP_MASK_B;
    for (uint8_t k = 0; k < N_AXES; k++) {
        Axis &a = axes[k];
        a.inc = 0;
        a.acc = 0;
        a.v = 0;
        a.target = a.pos;
        a.hold = true;
    }
    interrupts();
}

bool motion_set_limits(uint8_t axis, int32_t lo, int32_t hi, int32_t speed, int32_t accel) {
    Axis &a = axes[axis];
    a.lo = lo;
    a.hi = hi;
    a.vmax = (float)speed;
    a.accel = (float)accel;
    noInterrupts();
    int32_t t = a.target;
    interrupts();
    int32_t c = clamp32(t, lo, hi);
    if (c == t) return false;
    noInterrupts();
    a.target = c;
    interrupts();
    return true;
}

bool motion_moving() {
    for (uint8_t k = 0; k < N_AXES; k++) {
        noInterrupts();
        bool m = axes[k].inc != 0 || axes[k].pos != axes[k].target;
        interrupts();
        if (m) return true;
    }
    return false;
}

bool motion_set_positions(const int32_t *positions) {
    if (motion_moving()) return false;
    noInterrupts();
    for (uint8_t k = 0; k < N_AXES; k++) {
        axes[k].pos = axes[k].target = positions[k];
        axes[k].acc = 0;
        axes[k].v = 0;
    }
    interrupts();
    return true;
}

void motion_positions(int32_t *out) {
    noInterrupts();
    for (uint8_t k = 0; k < N_AXES; k++) out[k] = axes[k].pos;
    interrupts();
}

void motion_targets(int32_t *out) {
    noInterrupts();
    for (uint8_t k = 0; k < N_AXES; k++) out[k] = axes[k].target;
    interrupts();
}
