"""Cross-check of the Create 2 emulator with pycreate2, a third-party Open Interface client.

Usage: python pycreate2_check.py <serial port>

Drives the robot with pycreate2's own calls (start, safe, drive_direct, get_sensors, which
reads the 80-byte packet 100) and prints one line `RESULT {json}` with what pycreate2 decoded.
Deleting the Create2 object runs pycreate2's shutdown (drive_stop, LEDs, digits, Stop 173).
"""
import json
import sys
import time

from pycreate2 import Create2


def sensors(bot):
    s = bot.get_sensors()
    return {
        "mode": s.open_interface_mode,
        "voltage": s.voltage,
        "current": s.current,
        "charge": s.battery_charge,
        "capacity": s.battery_capacity,
        "enc_left": s.encoder_counts_left,
        "enc_right": s.encoder_counts_right,
        "vel_right": s.velocity_right,
        "vel_left": s.velocity_left,
        "bump_left": s.bumps_wheeldrops.bump_left,
        "bump_right": s.bumps_wheeldrops.bump_right,
        "stream_packets": s.oi_stream_num_packets,
    }


def main():
    port = sys.argv[1]
    bot = Create2(port)
    bot.start()
    bot.safe()
    before = sensors(bot)
    t0 = time.monotonic()
    bot.drive_direct(100, 100)
    time.sleep(1.0)
    moving = sensors(bot)
    bot.drive_direct(0, 0)
    t1 = time.monotonic()
    time.sleep(0.1)
    stopped = sensors(bot)
    print("RESULT " + json.dumps({
        "before": before,
        "moving": moving,
        "stopped": stopped,
        "drive_seconds": t1 - t0,
    }), flush=True)
    del bot


if __name__ == "__main__":
    main()
