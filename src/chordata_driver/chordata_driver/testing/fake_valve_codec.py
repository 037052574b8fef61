"""The fake valve board's own frame codec (no rclpy), written from the README's frame table, not from
serial_protocol: a mistake made the same way in the driver's encoder and decoder still fails."""


SOF, SETPOINTS, VENT, ACK, NAK = 0xA5, 0x01, 0x02, 0x81, 0x82
FLAG_WATCHDOG = 0x01
NAK_BAD_TYPE, NAK_BAD_COUNT, NAK_OUT_OF_RANGE = 1, 2, 3


def _crc_table():
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = (c << 1) ^ 0x1021 if c & 0x8000 else c << 1
        table.append(c & 0xFFFF)
    return table


class WireCodec:
    """The frame format, table-driven CRC and hand-built bytes (independent of serial_protocol)."""
    TABLE = _crc_table()

    @classmethod
    def crc(cls, data):
        c = 0xFFFF
        for b in data:
            c = ((c << 8) & 0xFFFF) ^ cls.TABLE[(c >> 8) ^ b]
        return c

    @classmethod
    def build(cls, ftype, seq, flags, counts=()):
        body = bytearray([5 + 2 * len(counts), ftype, seq & 0xFF, (seq >> 8) & 0xFF, flags, len(counts)])
        for c in counts:
            body += bytes([c & 0xFF, (c >> 8) & 0xFF])
        crc = cls.crc(body)
        return bytes([SOF]) + bytes(body) + bytes([crc >> 8, crc & 0xFF])       # CRC high byte first

    def __init__(self):
        self.buf = bytearray()
        self.errors = 0                      # bad LEN, bad CRC, N not matching LEN, junk

    def feed(self, data):
        """-> [(type, seq, flags, counts)]; on any doubt drop one byte and hunt for SOF again."""
        self.buf += data
        frames = []
        while self.buf:
            if self.buf[0] != SOF:
                self.errors += 1
                del self.buf[0]
                continue
            if len(self.buf) < 2:
                break
            n_body = self.buf[1]
            if not 5 <= n_body <= 69 or (n_body - 5) % 2:
                self.errors += 1
                del self.buf[0]
                continue
            if len(self.buf) < n_body + 4:
                break
            body = self.buf[1:2 + n_body]
            crc = self.buf[2 + n_body] << 8 | self.buf[3 + n_body]
            if self.crc(body) != crc or 2 * body[5] != n_body - 5:
                self.errors += 1
                del self.buf[0]
                continue
            counts = tuple(body[6 + 2 * i] | body[7 + 2 * i] << 8 for i in range(body[5]))
            frames.append((body[1], body[2] | body[3] << 8, body[4], counts))
            del self.buf[:n_body + 4]
        return frames
