#!/usr/bin/env python3
"""Writes the committed seed corpus of the cris fuzz targets (seeds/<target>/), run once by hand.

Each input starts with the targets' control byte (chunk size in bits 0-5, flush between chunks
in bit 6, and for `stream_parser` the driver's layout in bit 7), then real traffic:
- `slcan_parser`: the lines an slcan adapter (CANable, Lawicel) sends and answers — CiA 402
  SDO/PDO/NMT frames as `t`/`T`/`r`/`R` lines with and without timestamps, `z`/`Z` acks, the
  bitrate, open/close, version and serial-number lines, BEL, a line cut in the middle;
- `stream_parser`: Create 2 sensor stream frames (opcode 148) with the driver's packet list
  (7, 9, 10, 11, 12, 22, 23, 25, 26, 35, 43, 44) as the robot sends them every 15 ms, with
  noise before them, a bad checksum, a frame cut short, and a one-packet stream.
"""
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


def write(target, name, ctl, data):
    d = os.path.join(HERE, 'seeds', target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), 'wb') as f:
        f.write(bytes([ctl]) + data)


# --- slcan ---
def std(can_id, data, ts=None):
    s = 't%03X%d%s' % (can_id, len(data), data.hex().upper())
    if ts is not None:
        s += '%04X' % ts
    return (s + '\r').encode()


def ext(can_id, data):
    return ('T%08X%d%s\r' % (can_id, len(data), data.hex().upper())).encode()


sdo_read = std(0x601, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]))          # read statusword
sdo_resp = std(0x581, bytes([0x4B, 0x41, 0x60, 0, 0x37, 0x06, 0, 0]))    # 0x0637
tpdo = std(0x181, struct.pack('<Hi', 0x0637, 123456), ts=0x1234)
nmt = std(0x000, bytes([0x01, 0x00]))
heartbeat = std(0x701, bytes([0x05]))
write('slcan_parser', 'sdo_exchange', 0x3F, b'S6\rO\r' + sdo_read + b'z\r' + sdo_resp)
write('slcan_parser', 'pdo_stream', 0x07, b''.join([tpdo] * 4) + heartbeat + nmt)
write('slcan_parser', 'extended_and_rtr', 0x4A,
      ext(0x18FF50E5, bytes(range(8))) + b'Z\r' + b'r1230\r' + b'R1ABCDEF08\r')
write('slcan_parser', 'adapter_answers', 0x3F, b'V1013\rvSTM32\rNA123\r\x07\r' + b's031C\rC\r')
write('slcan_parser', 'cut_line', 0x02, sdo_resp[:9] + b'\r' + tpdo + b'd12380011223344556677\r')

# --- Create 2 stream ---
SIZES = {7: 1, 9: 1, 10: 1, 11: 1, 12: 1, 22: 2, 23: 2, 25: 2, 26: 2, 35: 1, 43: 2, 44: 2}
DRIVER = [7, 9, 10, 11, 12, 22, 23, 25, 26, 35, 43, 44]


def frame(packets):
    body = b''
    for pid, value in packets:
        body += bytes([pid]) + value.to_bytes(SIZES[pid], 'big', signed=value < 0)
    f = bytes([19, len(body)]) + body
    return f + bytes([(-sum(f)) & 0xFF])


def driver_frame(tick):
    vals = {7: 0, 9: 0, 10: 0, 11: 0, 12: 0, 22: 15200, 23: -350 - tick, 25: 2400 - tick,
            26: 2696, 35: 2, 43: (100 * tick) & 0xFFFF, 44: (98 * tick) & 0xFFFF}
    if tick == 3:
        vals[7] = 0x02  # left bumper
    return frame([(p, vals[p]) for p in DRIVER])


stream = b''.join(driver_frame(t) for t in range(6))
write('stream_parser', 'driver_stream', 0x80 | 0x3F, stream)
write('stream_parser', 'driver_stream_chunked', 0x80 | 0x05, b'\x00\x13\x42' + stream)
bad = bytearray(driver_frame(7))
bad[-1] ^= 0x55
write('stream_parser', 'bad_checksum_then_good', 0x80 | 0x3F, bytes(bad) + driver_frame(8))
write('stream_parser', 'cut_short', 0xC0 | 0x10, driver_frame(9)[:20] + driver_frame(10))
write('stream_parser', 'one_packet_stream', 0x3F, b''.join(frame([(35, 3)]) for _ in range(4)))
