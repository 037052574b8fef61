// Host build of the valve firmware: the sketch's setup()/loop() on a PC, for the driver's tests.
//
// Serial is the master side of a pseudo-terminal; the first line on stdout is `PORT /dev/pts/N`
// (the slave, which the driver opens as it would /dev/ttyACM0). Then one line per event of the
// firmware (RX, DUP, NAK, WDT, BAD) and per change of a valve output (PWM pin duty). The valves
// are simulated: each pressure follows its setpoint with a first-order lag (20 ms), read back by
// analogRead through the same scaling as the board. Exits when stdin closes (the test is gone);
// a byte 'S' on stdin is answered `SYNC` on stdout, after every event so far.
#include <Arduino.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <cmath>

#include "board_config.h"

void setup();
void loop();

HostSerial Serial;

static int master_fd = -1;
static uint8_t rx[4096];
static size_t rx_len = 0, rx_pos = 0;
static uint32_t duty[256];
static double pressure_kpa[chordata::N_CHANNELS];
static double plant_t = -1.0;
static const double TAU_S = 0.02;

static double now_s() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}
static const double T0 = now_s();

uint32_t millis() { return static_cast<uint32_t>((now_s() - T0) * 1000.0); }
void pinMode(uint8_t, uint8_t) {}
void analogWriteResolution(int) {}
void analogReadResolution(int) {}

void analogWrite(uint8_t pin, uint32_t value) {
  if (duty[pin] != value) printf("PWM %u %u\n", pin, value);
  duty[pin] = value;
}

static void step_plant() {
  double t = now_s();
  double a = plant_t < 0 ? 1.0 : 1.0 - std::exp(-(t - plant_t) / TAU_S);
  plant_t = t;
  for (uint8_t ch = 0; ch < chordata::N_CHANNELS; ++ch) {
    double target = duty[VALVE_PWM_PINS[ch]] * double(VALVE_FULL_SCALE_KPA) / ((1u << PWM_BITS) - 1);
    pressure_kpa[ch] += (target - pressure_kpa[ch]) * a;
  }
}

int analogRead(uint8_t pin) {
  step_plant();
  for (uint8_t ch = 0; ch < chordata::N_CHANNELS; ++ch)
    if (PRESSURE_PINS[ch] == pin)
      return static_cast<int>(std::lround(pressure_kpa[ch] / VALVE_FULL_SCALE_KPA * ((1u << ADC_BITS) - 1)));
  return 0;
}

void HostSerial::begin(unsigned long) {}

int HostSerial::available() {
  if (rx_pos == rx_len) {
    rx_pos = rx_len = 0;
    ssize_t n = ::read(master_fd, rx, sizeof(rx));   // non-blocking; EIO while nobody has the port open
    if (n > 0) rx_len = static_cast<size_t>(n);
  }
  return static_cast<int>(rx_len - rx_pos);
}

int HostSerial::read() { return available() ? rx[rx_pos++] : -1; }

size_t HostSerial::write(const uint8_t* data, size_t n) {
  ssize_t w = ::write(master_fd, data, n);           // lost if nobody listens, as on a real wire
  return w > 0 ? static_cast<size_t>(w) : 0;
}

void host_event(const char* what, uint16_t seq, uint8_t type_or_code, const uint16_t* values, uint8_t n) {
  printf("%s %u %u", what, seq, type_or_code);
  for (uint8_t i = 0; i < n; ++i) printf(" %u", values[i]);
  printf("\n");
}

int main() {
  setvbuf(stdout, nullptr, _IOLBF, 0);
  master_fd = posix_openpt(O_RDWR | O_NOCTTY);
  if (master_fd < 0 || grantpt(master_fd) || unlockpt(master_fd)) {
    perror("pty");
    return 1;
  }
  const char* name = ptsname(master_fd);
  int slave = open(name, O_RDWR | O_NOCTTY);         // kept open: the master never sees a hangup
  termios tio;
  tcgetattr(slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave, TCSANOW, &tio);
  fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
  printf("PORT %s\n", name);
  setup();
  pollfd fds[2] = {{master_fd, POLLIN, 0}, {STDIN_FILENO, POLLIN, 0}};
  for (;;) {
    loop();
    step_plant();
    if (poll(fds, 2, 1) > 0 && (fds[1].revents & (POLLIN | POLLHUP))) {
      char c;
      if (::read(STDIN_FILENO, &c, 1) <= 0) return 0;
      if (c == 'S') printf("SYNC\n");             // every event before it has been printed
    }
    if (fds[0].revents & (POLLERR | POLLHUP)) usleep(1000);
  }
}
