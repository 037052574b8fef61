// Scaling and pin map of the valve board, shared by the sketch and the host build's simulated valves.
#pragma once
#include <stdint.h>

#include "valve_firmware.h"

#ifndef WATCHDOG_MS
#define WATCHDOG_MS 500UL          // no accepted frame for this long: vent (the host's own is 250 ms)
#endif
#ifndef VALVE_FULL_SCALE_KPA
#define VALVE_FULL_SCALE_KPA 100UL // pressure at a 10 V setpoint / a 10 V actual-value output
#endif
#ifndef PWM_BITS
#define PWM_BITS 8                 // Mega: 8; SAMD, Due, Teensy: 12 (analogWriteResolution)
#endif
#ifndef ADC_BITS
#define ADC_BITS 10                // Mega: 10; 12 where analogReadResolution(12) exists
#endif

extern const uint8_t VALVE_PWM_PINS[chordata::N_CHANNELS];   // PWM -> RC filter -> 0-10 V setpoint
extern const uint8_t PRESSURE_PINS[chordata::N_CHANNELS];    // actual value -> divider -> ADC
