// The valve board's protocol logic (see valve_firmware.h); plain C++, no Arduino calls.
#include "valve_firmware.h"

#include <string.h>

namespace chordata {

uint16_t crc16_ccitt(const uint8_t* data, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; ++i) {
    crc ^= static_cast<uint16_t>(data[i]) << 8;
    for (uint8_t b = 0; b < 8; ++b) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

static uint16_t get_u16le(const uint8_t* p) { return p[0] | (static_cast<uint16_t>(p[1]) << 8); }

uint8_t encode_frame(uint8_t type, uint16_t seq, uint8_t flags, const uint16_t* values, uint8_t n,
                     uint8_t* out) {
  uint8_t len = HEADER + 2 * n;
  out[0] = SOF;
  out[1] = len;
  out[2] = type;
  out[3] = seq & 0xFF;
  out[4] = seq >> 8;
  out[5] = flags;
  out[6] = n;
  for (uint8_t i = 0; i < n; ++i) {
    out[7 + 2 * i] = values[i] & 0xFF;
    out[8 + 2 * i] = values[i] >> 8;
  }
  uint16_t crc = crc16_ccitt(out + 1, 1 + len);          // LEN..VALUES
  out[2 + len] = crc >> 8;                                // big-endian, unlike the fields
  out[3 + len] = crc & 0xFF;
  return 4 + len;
}

ValveFirmware::ValveFirmware(const Hal& hal, const uint16_t* max_centi_kpa, uint32_t watchdog_ms)
    : crc_errors(0), bad_length(0), junk_bytes(0), watchdog_vents(0), hal_(hal), max_(max_centi_kpa),
      watchdog_ms_(watchdog_ms), len_(0), have_seq_(false), armed_(false), last_seq_(0), flags_(0),
      ack_flags_(0), last_rx_ms_(0) {
  memset(setpoints_, 0, sizeof(setpoints_));
}

void ValveFirmware::begin(uint32_t now_ms) {
  vent();
  last_rx_ms_ = now_ms;
}

void ValveFirmware::vent() {
  for (uint8_t ch = 0; ch < N_CHANNELS; ++ch) {
    setpoints_[ch] = 0;
    hal_.set_valve(ch, 0);
  }
}

void ValveFirmware::poll(uint32_t now_ms) {
  if (!armed_ || now_ms - last_rx_ms_ <= watchdog_ms_) return;   // unsigned: survives the wrap
  bool pressurised = false;
  for (uint8_t ch = 0; ch < N_CHANNELS; ++ch) pressurised |= setpoints_[ch] != 0;
  if (!pressurised) return;
  vent();                                    // the host is silent: the safe state, on our own
  flags_ |= FLAG_WATCHDOG;                   // told to the host in the ACK of its next new request
  ++watchdog_vents;
  if (hal_.event) hal_.event("WDT", last_seq_, 0, setpoints_, N_CHANNELS);
}

void ValveFirmware::feed(uint8_t byte, uint32_t now_ms) {
  buf_[len_++] = byte;
  process(now_ms);
}

void ValveFirmware::drop(uint8_t n) {
  memmove(buf_, buf_ + n, len_ - n);
  len_ -= n;
}

// Framing by length: hunt SOF, check LEN, wait for the rest, check the CRC; on a bad LEN or CRC
// drop the SOF byte only and hunt again in what is buffered (resynchronises after junk).
void ValveFirmware::process(uint32_t now_ms) {
  while (len_) {
    if (buf_[0] != SOF) {
      ++junk_bytes;
      drop(1);
      continue;
    }
    if (len_ < 2) return;
    uint8_t len = buf_[1];
    if (len < HEADER || len > HEADER + 2 * MAX_CHANNELS || (len - HEADER) % 2) {
      ++bad_length;
      if (hal_.event) hal_.event("BAD", 0, 1, 0, 0);
      drop(1);
      continue;
    }
    uint8_t total = 4 + len;
    if (len_ < total) return;
    uint16_t crc = (static_cast<uint16_t>(buf_[2 + len]) << 8) | buf_[3 + len];
    if (crc16_ccitt(buf_ + 1, 1 + len) != crc) {
      ++crc_errors;                          // ignored: the host's retry covers it
      if (hal_.event) hal_.event("BAD", 0, 2, 0, 0);
      drop(1);
      continue;
    }
    uint8_t n = buf_[6];
    if (2 * n != len - HEADER) {
      ++bad_length;
      if (hal_.event) hal_.event("BAD", 0, 1, 0, 0);
      drop(1);
      continue;
    }
    handle(buf_[2], get_u16le(buf_ + 3), buf_ + 7, n, now_ms);
    drop(total);
  }
}

uint8_t ValveFirmware::check(uint8_t type, const uint8_t* values, uint8_t n) const {
  if (type == SETPOINTS) {
    if (n != N_CHANNELS) return NAK_BAD_COUNT;
    for (uint8_t ch = 0; ch < N_CHANNELS; ++ch)
      if (get_u16le(values + 2 * ch) > max_[ch]) return NAK_OUT_OF_RANGE;   // refused, not clamped
    return 0;
  }
  if (type == VENT) return n ? NAK_BAD_COUNT : 0;
  return NAK_BAD_TYPE;
}

void ValveFirmware::handle(uint8_t type, uint16_t seq, const uint8_t* values, uint8_t n, uint32_t now_ms) {
  uint8_t code = check(type, values, n);
  if (code) {                                // nothing applied, the watchdog not fed
    if (hal_.event) hal_.event("NAK", seq, code, 0, 0);
    reply(NAK, seq, code, false);
    return;
  }
  last_rx_ms_ = now_ms;
  armed_ = true;
  if (have_seq_ && seq == last_seq_) {       // a retry: apply nothing, answer again
    if (hal_.event) hal_.event("DUP", seq, type, 0, 0);
  } else {
    have_seq_ = true;
    last_seq_ = seq;
    ack_flags_ = flags_;                     // the watchdog flag goes out once, in this ACK
    flags_ &= ~FLAG_WATCHDOG;
    for (uint8_t ch = 0; ch < N_CHANNELS; ++ch) {
      setpoints_[ch] = type == SETPOINTS ? get_u16le(values + 2 * ch) : 0;
      hal_.set_valve(ch, setpoints_[ch]);
    }
    if (hal_.event) hal_.event("RX", seq, type, setpoints_, N_CHANNELS);
  }
  reply(ACK, seq, ack_flags_, true);
}

void ValveFirmware::reply(uint8_t type, uint16_t seq, uint8_t flags, bool with_pressures) {
  uint16_t measured[N_CHANNELS];
  uint8_t n = 0;
  if (with_pressures)
    for (n = 0; n < N_CHANNELS; ++n) measured[n] = hal_.read_pressure(n);
  uint8_t out[MAX_FRAME];
  hal_.send(out, encode_frame(type, seq, flags, measured, n, out));
}

}  // namespace chordata
