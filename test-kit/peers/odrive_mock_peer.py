"""Two ODrive axes played by odrive-can's ODriveCANMock over python-can's slcan interface.

Usage: python odrive_mock_peer.py <serial port> [--left 1] [--right 2]

odrive-can (PyPI, 2.1.0) is a third-party package (ROX Automation), not the vendor's. Its mock
speaks the CAN Simple messages of firmware 0.6.10 from the package's DBC file, and no more:
- heartbeat every 0.2 s and encoder estimates every 0.1 s (a real ODrive: 100 ms and 10 ms);
- Set_Axis_State sleeps 0.5 s and then takes any state (no calibration, no refusal); its
  message handler is blocked meanwhile;
- Set_Input_Vel is applied in velocity control (also in IDLE), ramping at 10 rev/s^2;
- Axis_Error is always 0: no error, Estop and Clear_Errors are decoded and ignored;
- remote frames are answered with zeros, whatever the values;
- data frames whose length differs from the DBC's are dropped.
So a test against it can check the bring-up sequence, the setpoints (exact f32 values), the
odometry against the mock's own integrated positions, the heartbeat and what answers a remote
frame; not errors, not the values of answers.

Both mocks share one python-can bus through a fan-out: each ODriveCANMock starts its own
Notifier, and two Notifiers reading one bus would split the frames between them.

Standard input takes commands: `state` prints `STATE {json}` (per axis: axis state, control and
input mode, setpoint, position, velocity), `quit` exits. The script prints `READY` once the
mocks run.
"""
import argparse
import json
import logging
import queue
import sys
import threading

import can
from odrive_can.mock import ODriveCANMock


class FanoutBus(can.BusABC):
    """One mock's view of the shared bus: frames from a queue, sends to the real bus."""

    def __init__(self, real, lock):
        super().__init__(channel="fanout")
        self.real = real
        self.lock = lock
        self.queue = queue.Queue()

    def _recv_internal(self, timeout):
        try:
            return self.queue.get(timeout=timeout), False
        except queue.Empty:
            return None, False

    def send(self, msg, timeout=None):
        with self.lock:
            self.real.send(msg)

    def shutdown(self):
        pass


def name(v):
    return str(v) if v is not None else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("port")
    ap.add_argument("--left", type=int, default=1)
    ap.add_argument("--right", type=int, default=2)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)

    # python-can sleeps 2 s after opening an slcan port by default; a pty needs no settling.
    real = can.Bus(interface="slcan", channel=args.port, sleep_after_open=0)
    lock = threading.Lock()
    views = {n: FanoutBus(real, lock) for n in (args.left, args.right)}
    stop = threading.Event()

    def reader():
        while not stop.is_set():
            msg = real.recv(0.05)
            if msg is not None:
                for v in views.values():
                    v.queue.put(msg)

    threading.Thread(target=reader, daemon=True).start()
    mocks = {n: ODriveCANMock(axis_id=n, can_bus=v) for n, v in views.items()}
    for m in mocks.values():
        threading.Thread(target=m.start, daemon=True).start()

    def state():
        out = {}
        for n, m in mocks.items():
            o = m.odrive
            out[str(n)] = {
                "axis_state": name(o.axis_state), "control_mode": name(o.control_mode),
                "input_mode": name(o.input_mode), "setpoint": o.model.setpoint,
                "position": o.position, "velocity": o.velocity,
            }
        return out

    print("READY", flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "state":
            print("STATE " + json.dumps(state()), flush=True)
        elif words[0] == "quit":
            break
        else:
            print(f"ERROR unknown command {line.strip()!r}", flush=True)
    print("STATE " + json.dumps(state()), flush=True)
    stop.set()


if __name__ == "__main__":
    main()
