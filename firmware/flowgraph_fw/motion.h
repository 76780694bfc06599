// Non-blocking, acceleration-limited motion for three STEP/DIR axes (see motion.cpp).
#pragma once
#include <stdint.h>

#define N_AXES 3
#define STEP_HZ 20000UL      // Timer1 step tick; one STEP pulse lasts one tick
#define MAX_SPEED 10000L     // steps/s: at most one pulse every other tick
#define MAX_ACCEL 1000000L   // steps/s^2

void motion_init();
// Recompute every axis's velocity after dt seconds (call about every millisecond).
void motion_update(float dt);
// Set absolute targets, clamped to each axis's limits; returns the clamp mask (bit k = axis k).
uint8_t motion_set_targets(const int32_t *targets);
// Decelerate to rest: each target becomes the point where its axis can stop.
void motion_stop();
// Stop at once, without deceleration (emergency stop).
void motion_halt();
// Set one axis's limits; returns true when its target had to be clamped into them.
bool motion_set_limits(uint8_t axis, int32_t lo, int32_t hi, int32_t speed, int32_t accel);
// Declare the current positions (targets too); false (and nothing done) unless all axes are at rest.
bool motion_set_positions(const int32_t *positions);
bool motion_moving();
void motion_positions(int32_t *out);
void motion_targets(int32_t *out);
