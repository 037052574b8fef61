// The few Arduino calls the sketch makes, for a PC (g++): Serial is a pty, analogWrite drives
// simulated valves, analogRead reads their simulated pressures, millis is the monotonic clock.
#pragma once
#include <stddef.h>
#include <stdint.h>

#define OUTPUT 1
#define INPUT 0
enum { A0 = 54, A1, A2, A3, A4, A5, A6, A7, A8, A9, A10, A11, A12, A13, A14, A15 };  // as on a Mega

uint32_t millis();
void pinMode(uint8_t pin, uint8_t mode);
void analogWrite(uint8_t pin, uint32_t value);
int analogRead(uint8_t pin);
void analogWriteResolution(int bits);
void analogReadResolution(int bits);

class HostSerial {
 public:
  void begin(unsigned long baud);
  int available();
  int read();
  size_t write(const uint8_t* data, size_t n);
};
extern HostSerial Serial;

void host_event(const char* what, uint16_t seq, uint8_t type_or_code, const uint16_t* values, uint8_t n);
