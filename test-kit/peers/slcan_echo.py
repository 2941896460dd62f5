"""python-can's slcan interface at the far end of a cable, to cross-check the Rust slcan codec.

Usage: python slcan_echo.py <serial port>

Prints `READY`, sends a fixed set of frames (standard, extended, remote, empty, 8 bytes),
then prints every frame it receives as `RX <id hex> <extended 0/1> <remote 0/1> <dlc> <data
hex>` and echoes it back with the identifier plus one, until `quit` arrives on stdin.
"""
import sys
import threading

import can

FRAMES = [
    can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes.fromhex("DEADBEEF")),
    can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=bytes(range(8))),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=2),
    can.Message(arbitration_id=0x000, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, is_remote_frame=True, dlc=0),
]


def main():
    # python-can sleeps 2 s after opening an slcan port by default; a pty needs no settling.
    bus = can.Bus(interface="slcan", channel=sys.argv[1], bitrate=1000000, sleep_after_open=0.05)
    quit_event = threading.Event()

    def stdin_reader():
        for line in sys.stdin:
            if line.strip() == "quit":
                break
        quit_event.set()

    threading.Thread(target=stdin_reader, daemon=True).start()
    print("READY", flush=True)
    for m in FRAMES:
        bus.send(m)
    while not quit_event.is_set():
        msg = bus.recv(0.05)
        if msg is None:
            continue
        print("RX %X %d %d %d %s" % (msg.arbitration_id, int(msg.is_extended_id),
                                     int(msg.is_remote_frame), msg.dlc,
                                     bytes(msg.data).hex().upper() or "-"), flush=True)
        limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
        echo = can.Message(arbitration_id=(msg.arbitration_id + 1) & limit,
                           is_extended_id=msg.is_extended_id,
                           is_remote_frame=msg.is_remote_frame,
                           dlc=msg.dlc, data=None if msg.is_remote_frame else msg.data)
        bus.send(echo)
    bus.shutdown()
    print("BYE", flush=True)


if __name__ == "__main__":
    main()
