// Chordata valve board: nine proportional pressure valves behind the driver's serial protocol.
//
// Board: Arduino Mega 2560 (or any board with 9 PWM outputs and 9 analog inputs; see the
// package README for the wiring). Each valve takes a 0-10 V setpoint: PWM -> RC low-pass ->
// x2 op-amp; its 0-10 V actual-pressure output comes back through a 2:1 divider to an ADC pin.
// All protocol logic is in valve_firmware.cpp; this file is the board: pins, scaling, loop.
#include <Arduino.h>
#if defined(__AVR__)
#include <avr/wdt.h>
#endif
#include "board_config.h"
#include "valve_firmware.h"

const uint8_t VALVE_PWM_PINS[chordata::N_CHANNELS] = {2, 3, 4, 5, 6, 7, 8, 9, 10};
const uint8_t PRESSURE_PINS[chordata::N_CHANNELS] = {A0, A1, A2, A3, A4, A5, A6, A7, A8};
// The board's own limit, whatever the host asks: 40.00 kPa (the bellows' rating) per channel.
static const uint16_t MAX_CENTI_KPA[chordata::N_CHANNELS] = {4000, 4000, 4000, 4000, 4000,
                                                              4000, 4000, 4000, 4000};

static const uint32_t FULL_SCALE = VALVE_FULL_SCALE_KPA * 100UL;   // in 0.01 kPa
static const uint32_t PWM_MAX = (1UL << PWM_BITS) - 1;
static const uint32_t ADC_MAX = (1UL << ADC_BITS) - 1;

static void set_valve(uint8_t ch, uint16_t centi_kpa) {
  analogWrite(VALVE_PWM_PINS[ch], (uint32_t)centi_kpa * PWM_MAX / FULL_SCALE);   // rounded down
}

static uint16_t read_pressure(uint8_t ch) {
  uint32_t v = (uint32_t)analogRead(PRESSURE_PINS[ch]) * FULL_SCALE / ADC_MAX;
  return v > 0xFFFF ? 0xFFFF : (uint16_t)v;
}

static void send(const uint8_t* data, uint8_t n) { Serial.write(data, n); }

#ifdef CHORDATA_HOST
static const chordata::Hal HAL = {set_valve, read_pressure, send, host_event};
#else
static const chordata::Hal HAL = {set_valve, read_pressure, send, 0};
#endif
static chordata::ValveFirmware fw(HAL, MAX_CENTI_KPA, WATCHDOG_MS);

void setup() {
  for (uint8_t ch = 0; ch < chordata::N_CHANNELS; ++ch) pinMode(VALVE_PWM_PINS[ch], OUTPUT);
#if PWM_BITS != 8
  analogWriteResolution(PWM_BITS);
#endif
#if ADC_BITS != 10
  analogReadResolution(ADC_BITS);
#endif
  fw.begin(millis());                // vented from power-up
  Serial.begin(115200);              // 8N1; on USB CDC boards the rate is ignored
#if defined(__AVR__)
  wdt_enable(WDTO_250MS);            // a hung loop resets the board, and setup() vents again
#endif
}

void loop() {
#if defined(__AVR__)
  wdt_reset();
#endif
  while (Serial.available() > 0) fw.feed((uint8_t)Serial.read(), millis());
  fw.poll(millis());
}
