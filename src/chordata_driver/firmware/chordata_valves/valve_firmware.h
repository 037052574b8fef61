// The valve board's protocol logic: framing, CRC, requests, limits, watchdog (no Arduino calls).
//
// It speaks the frame format of chordata_driver/serial_protocol.py (see the package README):
//   SOF 0xA5 | LEN | TYPE | SEQ (u16 LE) | FLAGS | N | N x u16 LE (0.01 kPa) | CRC-16/CCITT-FALSE BE
// The board is reached through a Hal of plain function pointers, so the same code runs on the
// microcontroller (chordata_valves.ino) and on a PC (host/host_shim.cpp) under the driver's tests.
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace chordata {

const uint8_t SOF = 0xA5;
const uint8_t SETPOINTS = 0x01, VENT = 0x02, ACK = 0x81, NAK = 0x82;
const uint8_t FLAG_WATCHDOG = 0x01;
const uint8_t NAK_BAD_TYPE = 1, NAK_BAD_COUNT = 2, NAK_OUT_OF_RANGE = 3;
const uint8_t N_CHANNELS = 9;
const uint8_t MAX_CHANNELS = 32;              // the largest N a frame may carry (LEN <= 69)
const uint8_t HEADER = 5;                     // TYPE, SEQ (2), FLAGS, N
const uint8_t MAX_FRAME = 2 + HEADER + 2 * MAX_CHANNELS + 2;

uint16_t crc16_ccitt(const uint8_t* data, size_t n, uint16_t crc = 0xFFFF);

// Builds a frame into out (at least MAX_FRAME bytes); returns its length.
uint8_t encode_frame(uint8_t type, uint16_t seq, uint8_t flags, const uint16_t* values, uint8_t n,
                     uint8_t* out);

struct Hal {
  void (*set_valve)(uint8_t channel, uint16_t centi_kpa);   // drive one valve's setpoint
  uint16_t (*read_pressure)(uint8_t channel);               // measured, 0.01 kPa
  void (*send)(const uint8_t* data, uint8_t n);             // bytes to the host
  // Optional (host build): what happened, for the tests. what: "RX", "DUP", "NAK", "WDT", "BAD".
  void (*event)(const char* what, uint16_t seq, uint8_t type_or_code, const uint16_t* values, uint8_t n);
};

class ValveFirmware {
 public:
  // max_centi_kpa: the board's own limit per channel (a frame above it is refused with a NAK);
  // watchdog_ms: no accepted frame for this long vents every channel, without the host.
  ValveFirmware(const Hal& hal, const uint16_t* max_centi_kpa, uint32_t watchdog_ms);
  void begin(uint32_t now_ms);                 // power-up: vent
  void feed(uint8_t byte, uint32_t now_ms);    // one received byte
  void poll(uint32_t now_ms);                  // the watchdog; call every loop()
  void vent();

  uint16_t setpoint(uint8_t ch) const { return setpoints_[ch]; }
  uint32_t crc_errors, bad_length, junk_bytes, watchdog_vents;

 private:
  void process(uint32_t now_ms);
  void drop(uint8_t n);
  void handle(uint8_t type, uint16_t seq, const uint8_t* values, uint8_t n, uint32_t now_ms);
  uint8_t check(uint8_t type, const uint8_t* values, uint8_t n) const;
  void reply(uint8_t type, uint16_t seq, uint8_t flags, bool with_pressures);

  Hal hal_;
  const uint16_t* max_;
  uint32_t watchdog_ms_;
  uint8_t buf_[MAX_FRAME];
  uint8_t len_;
  uint16_t setpoints_[N_CHANNELS];
  bool have_seq_, armed_;
  uint16_t last_seq_;
  uint8_t flags_, ack_flags_;
  uint32_t last_rx_ms_;
};

}  // namespace chordata
