"""Two CiA 402 drives played by python-canopen LocalNodes over python-can's slcan interface.

Usage: python cia402_peer.py <serial port> [--left 2] [--right 3] [--positions L,R] [--eds FILE]

The drives follow the specification of cris_sim::cia402 (the Rust simulator), written from
CiA 301 and CiA 402:

- NMT slave: boot-up, then Pre-operational; Start / Stop / Enter pre-operational; Reset node
  and Reset communication restore the communication parameters and send a boot-up message.
- Heartbeat producer at 0x1017 ms (LocalNode's NmtSlave).
- SDO server: LocalNode's, with write callbacks that enforce the CiA 301 PDO rules (mapping
  only while the PDO is disabled and sub 0 is zero; only mappable objects; the COB-ID of a
  valid PDO cannot change).
- PDOs: LocalNode does not apply received RPDOs, so this script subscribes to the configured
  RPDO COB-IDs itself, unpacks them through the mapping and applies them (controlword, target
  velocity, mode). TPDOs are packed from the mapping and sent every event timer period and when
  the statusword changes, while the node is Operational. RPDO deadline monitoring (0x1400:5):
  no RPDO for that long in Operation enabled is a fault with EMCY 0x8250.
- CiA 402 state machine on controlword writes (RPDO or SDO); in profile velocity mode and
  Operation enabled the velocity actual equals the target velocity; the position actual
  integrates it exactly (integer nanoseconds) and wraps at 32 bits.
- With `--eds FILE` the object dictionary is the EDS file's (python-canopen's `import_od`):
  what it lacks does not exist (LocalNode aborts 0x06020000 / 0x06090011), its `const` and
  `ro` entries refuse writes (0x06010002: a fixed mapping), only its PDOMapping=1 objects can be
  mapped. Then also: the heartbeat consumer (0x1016: timing starts at the producer's first
  heartbeat; a timeout sends EMCY 0x8130, applies 0x6007 — 1 fault, 2 disable voltage, 3 quick
  stop — and goes NMT pre-operational) and synchronous PDOs (transmission type 1..240: RPDOs
  applied at the next SYNC, TPDOs sent every n-th SYNC).

Standard input takes commands: `state` prints `STATE {json}` (both drives), `fault NODE CODE`
injects a fault with that EMCY code, `quickstop NODE` a local quick stop, `quit` exits.
The script prints `READY {json}` once the bus is open and the drives have booted.
"""
import argparse
import json
import struct
import sys
import threading
import time

import canopen
from canopen import objectdictionary as od
from canopen.sdo.exceptions import SdoAbortedError

# CiA 402 states and their statusword bits (bits 0-6, with voltage enabled where it is on).
NOT_READY, SWITCH_ON_DISABLED, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT_REACTION, FAULT = range(8)
STATE_NAMES = ["Not ready to switch on", "Switch on disabled", "Ready to switch on", "Switched on",
               "Operation enabled", "Quick stop active", "Fault reaction active", "Fault"]
STATUS_BITS = [0x0000, 0x0040, 0x0021, 0x0033, 0x0037, 0x0017, 0x000F, 0x0008]
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400

OPERATIONAL, PRE_OPERATIONAL, STOPPED = 5, 127, 4
EMCY_RPDO_TIMEOUT = 0x8250
NS = 1_000_000_000

# Mappable objects: index -> (struct format, writable by RPDO)
MAPPABLE = {
    0x6040: ("<H", True), 0x6041: ("<H", False), 0x603F: ("<H", False),
    0x6060: ("<b", True), 0x6061: ("<b", False), 0x6064: ("<i", False),
    0x606C: ("<i", False), 0x60FF: ("<i", True),
}

ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_TOO_LONG = 0x06040042
ABORT_INCOMPATIBLE = 0x06040043
ABORT_INVALID_VALUE = 0x06090030


def wrap32(v):
    return ((v + 2**31) % 2**32) - 2**31


def trunc_div(a, b):
    """Division truncating toward zero, like Rust's `/` on integers."""
    q = abs(a) // b
    return q if a >= 0 else -q


def command(cw, previous):
    if cw & 0x80 and not previous & 0x80:
        return "fault_reset"
    if not cw & 0x02:
        return "disable_voltage"
    if not cw & 0x04:
        return "quick_stop"
    if not cw & 0x01:
        return "shutdown"
    if not cw & 0x08:
        return "switch_on"
    return "enable_operation"


TRANSITIONS = {
    (SWITCH_ON_DISABLED, "shutdown"): READY,
    (READY, "switch_on"): SWITCHED_ON,
    (READY, "enable_operation"): ENABLED,
    (READY, "disable_voltage"): SWITCH_ON_DISABLED,
    (READY, "quick_stop"): SWITCH_ON_DISABLED,
    (SWITCHED_ON, "enable_operation"): ENABLED,
    (SWITCHED_ON, "shutdown"): READY,
    (SWITCHED_ON, "disable_voltage"): SWITCH_ON_DISABLED,
    (SWITCHED_ON, "quick_stop"): SWITCH_ON_DISABLED,
    (ENABLED, "switch_on"): SWITCHED_ON,
    (ENABLED, "shutdown"): READY,
    (ENABLED, "disable_voltage"): SWITCH_ON_DISABLED,
    (ENABLED, "quick_stop"): QUICK_STOP,
    (QUICK_STOP, "disable_voltage"): SWITCH_ON_DISABLED,
    (FAULT, "fault_reset"): SWITCH_ON_DISABLED,
}


def variable(name, index, sub, dtype, access, default):
    v = od.ODVariable(name, index, sub)
    v.data_type = dtype
    v.access_type = access
    v.default = default
    return v


def record(name, index, members):
    r = od.ODRecord(name, index)
    for sub, (mname, dtype, access, default) in members.items():
        r.add_member(variable(mname, index, sub, dtype, access, default))
    return r


FORMATS = {od.INTEGER8: "<b", od.INTEGER16: "<h", od.INTEGER32: "<i",
           od.UNSIGNED8: "<B", od.UNSIGNED16: "<H", od.UNSIGNED32: "<I"}


def mappable_of(d):
    """The mappable objects of an object dictionary: index -> (struct format, writable)."""
    out = {}
    for index in list(d):
        obj = d[index]
        if isinstance(obj, od.ODVariable) and obj.pdo_mappable and obj.data_type in FORMATS:
            out[index] = (FORMATS[obj.data_type], "w" in obj.access_type)
    return out


def dictionary(node_id):
    d = od.ObjectDictionary()
    d.add_object(variable("Device type", 0x1000, 0, od.UNSIGNED32, "ro", 0x00020192))
    d.add_object(variable("Error register", 0x1001, 0, od.UNSIGNED8, "ro", 0))
    d.add_object(variable("Manufacturer device name", 0x1008, 0, od.VISIBLE_STRING, "const",
                          "python-canopen CiA 402 peer"))
    d.add_object(variable("Producer heartbeat time", 0x1017, 0, od.UNSIGNED16, "rw", 0))
    d.add_object(record("Identity", 0x1018, {
        0: ("Highest sub-index", od.UNSIGNED8, "ro", 4),
        1: ("Vendor-ID", od.UNSIGNED32, "ro", 0x0F0F),
        2: ("Product code", od.UNSIGNED32, "ro", 0x0402),
        3: ("Revision", od.UNSIGNED32, "ro", 1),
        4: ("Serial number", od.UNSIGNED32, "ro", node_id),
    }))
    for n in range(2):
        d.add_object(record(f"RPDO{n + 1} communication", 0x1400 + n, {
            0: ("Highest sub-index", od.UNSIGNED8, "ro", 5),
            1: ("COB-ID", od.UNSIGNED32, "rw", 0x80000000 | (0x200 + 0x100 * n + node_id)),
            2: ("Transmission type", od.UNSIGNED8, "rw", 255),
            5: ("Event timer", od.UNSIGNED16, "rw", 0),
        }))
        d.add_object(record(f"TPDO{n + 1} communication", 0x1800 + n, {
            0: ("Highest sub-index", od.UNSIGNED8, "ro", 5),
            1: ("COB-ID", od.UNSIGNED32, "rw", 0x80000000 | (0x180 + 0x100 * n + node_id)),
            2: ("Transmission type", od.UNSIGNED8, "rw", 255),
            3: ("Inhibit time", od.UNSIGNED16, "rw", 0),
            5: ("Event timer", od.UNSIGNED16, "rw", 0),
        }))
        for base, what in ((0x1600, "RPDO"), (0x1A00, "TPDO")):
            members = {0: ("Number of entries", od.UNSIGNED8, "rw", 0)}
            for s in range(1, 9):
                members[s] = (f"Entry {s}", od.UNSIGNED32, "rw", 0)
            d.add_object(record(f"{what}{n + 1} mapping", base + n, members))
    d.add_object(variable("Label", 0x2000, 0, od.VISIBLE_STRING, "rw", ""))
    d.add_object(variable("Error code", 0x603F, 0, od.UNSIGNED16, "ro", 0))
    d.add_object(variable("Controlword", 0x6040, 0, od.UNSIGNED16, "rw", 0))
    d.add_object(variable("Statusword", 0x6041, 0, od.UNSIGNED16, "ro", 0))
    d.add_object(variable("Quick stop option code", 0x605A, 0, od.INTEGER16, "rw", 2))
    d.add_object(variable("Modes of operation", 0x6060, 0, od.INTEGER8, "rw", 0))
    d.add_object(variable("Modes of operation display", 0x6061, 0, od.INTEGER8, "ro", 0))
    d.add_object(variable("Position actual value", 0x6064, 0, od.INTEGER32, "ro", 0))
    d.add_object(variable("Velocity actual value", 0x606C, 0, od.INTEGER32, "ro", 0))
    d.add_object(variable("Target velocity", 0x60FF, 0, od.INTEGER32, "rw", 0))
    return d


class Drive:
    """One CiA 402 drive on a LocalNode."""

    def __init__(self, network, node_id, position, lock, eds=None):
        self.network = network
        self.id = node_id
        self.lock = lock
        d = canopen.import_od(eds, node_id) if eds else dictionary(node_id)
        self.od = d
        self.mappable = mappable_of(d) if eds else MAPPABLE
        self.node = canopen.LocalNode(node_id, d)
        self.consumer_last = {}
        self.hb_subscriptions = set()
        self.consumer_silence_ms = None
        self.pending_rpdo = {}
        self.sync_count = 0
        self.emcy_log = []
        self.state = NOT_READY
        self.cw = 0
        self.mode = 0
        self.target = 0
        self.velocity = 0
        self.position = wrap32(position)
        self.remainder = 0
        self.error_code = 0
        self.error_register = 0
        self.last_step = None
        self.next_tpdo = [0, 0]
        self.last_sw = [None, None]
        self.last_rpdo = None
        self.rpdo_subscriptions = {}
        self.counters = {"rpdos": 0, "tpdos": 0, "controlwords": 0, "emcy": 0, "rpdo_timeouts": 0,
                         "sdo_writes": 0, "consumer_timeouts": 0, "syncs": 0}
        self.node.add_read_callback(self.on_read)
        self.node.add_write_callback(self.on_write)
        network.add_node(self.node)
        network.subscribe(0, self.on_nmt)
        network.subscribe(0x80, self.on_sync)

    # -- the object dictionary ---------------------------------------------------------------

    def raw(self, index, sub):
        return self.node.get_data(index, sub)

    def has(self, index, sub=0):
        if index not in self.od:
            return False
        obj = self.od[index]
        return sub == 0 if isinstance(obj, od.ODVariable) else sub in obj

    def u32(self, index, sub):
        return struct.unpack("<I", self.raw(index, sub))[0]

    def u16(self, index, sub):
        return struct.unpack("<H", self.raw(index, sub))[0]

    def u8(self, index, sub):
        return self.raw(index, sub)[0]

    def statusword(self):
        sw = STATUS_BITS[self.state] | SW_REMOTE
        if self.state == ENABLED and self.velocity == self.target:
            sw |= SW_TARGET_REACHED
        return sw

    def value(self, index):
        return {
            0x6040: self.cw, 0x6041: self.statusword(), 0x603F: self.error_code,
            0x6060: self.mode, 0x6061: self.mode, 0x6064: self.position,
            0x606C: self.velocity, 0x60FF: self.target,
        }.get(index)

    def on_read(self, index, subindex, od, **kwargs):
        if subindex == 0 and index in self.mappable:
            return self.value(index)
        if index == 0x1001:
            return self.error_register
        return None

    def on_write(self, index, subindex, od, data, **kwargs):
        """Runs before LocalNode stores `data`: validate, apply, or raise an abort."""
        self.counters["sdo_writes"] += 1
        if index in (0x1400, 0x1401, 0x1800, 0x1801) and subindex == 1:
            value = struct.unpack("<I", data)[0]
            current = self.u32(index, 1)
            if value & 0x20000000 or value & 0x7FF == 0:
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            if not value & 0x80000000 and not current & 0x80000000 and (value & 0x7FF) != (current & 0x7FF):
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            if index < 0x1800:
                self.resubscribe(index - 0x1400, value)
        elif index in (0x1800, 0x1801) and subindex == 3:
            if not self.u32(index, 1) & 0x80000000:
                raise SdoAbortedError(ABORT_INVALID_VALUE)
        elif index == 0x1016 and subindex > 0:
            producer = (struct.unpack("<I", data)[0] >> 16) & 0xFF
            self.consumer_last.pop(subindex, None)  # timing starts at the next heartbeat
            if producer and producer not in self.hb_subscriptions:
                self.hb_subscriptions.add(producer)

                def heard(can_id, data, timestamp, producer=producer):
                    self.on_producer_heartbeat(producer)

                self.network.subscribe(0x700 + producer, heard)
        elif index in (0x1600, 0x1601, 0x1A00, 0x1A01):
            comm = (0x1400 if index < 0x1A00 else 0x1800) + (index & 0xFF)
            if not self.u32(comm, 1) & 0x80000000:
                raise SdoAbortedError(ABORT_INCOMPATIBLE)
            if subindex == 0:
                count = data[0]
                if count > 8:
                    raise SdoAbortedError(ABORT_PDO_TOO_LONG)
                total = 0
                for s in range(1, count + 1):
                    entry = self.u32(index, s)
                    obj, bits = entry >> 16, entry & 0xFF
                    if obj not in self.mappable or (entry >> 8) & 0xFF != 0 \
                            or struct.calcsize(self.mappable[obj][0]) * 8 != bits:
                        raise SdoAbortedError(ABORT_NOT_MAPPABLE)
                    total += bits // 8
                if total > 8:
                    raise SdoAbortedError(ABORT_PDO_TOO_LONG)
            else:
                if self.u8(index, 0) != 0:
                    raise SdoAbortedError(ABORT_INCOMPATIBLE)
                entry = struct.unpack("<I", data)[0]
                obj, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
                receive = index < 0x1A00
                if obj not in self.mappable or sub != 0 \
                        or struct.calcsize(self.mappable[obj][0]) * 8 != bits \
                        or (receive and not self.mappable[obj][1]):
                    raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        elif index == 0x6040:
            with self.lock:
                self.apply_controlword(struct.unpack("<H", data)[0])
        elif index == 0x60FF:
            with self.lock:
                self.target = struct.unpack("<i", data)[0]
                self.update_velocity()
        elif index == 0x6060:
            with self.lock:
                self.mode = struct.unpack("<b", data)[0]
                self.update_velocity()
        elif index == 0x1017:
            pass  # LocalNode's NmtSlave starts or stops the heartbeat

    # -- NMT -------------------------------------------------------------------------------------

    def nmt_state(self):
        return self.node.nmt._state

    def boot(self):
        self.state = SWITCH_ON_DISABLED
        self.node.nmt.state = "INITIALISING"  # sends the boot-up message
        self.node.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat at 0x1017 (0: none)

    def on_nmt(self, can_id, data, timestamp):
        cmd, node = struct.unpack_from("BB", data)
        if node not in (0, self.id):
            return
        with self.lock:
            self.last_sw = [None, None]
            if cmd == 0x81:  # reset node: the application too
                self.state = SWITCH_ON_DISABLED
                self.cw = self.mode = self.target = 0
                self.error_code = self.error_register = 0
                self.update_velocity()
            if cmd in (0x81, 0x82):
                self.reset_communication()

    def reset_communication(self):
        for index in (0x1016, 0x1017, 0x1400, 0x1401, 0x1600, 0x1601, 0x1800, 0x1801, 0x1A00,
                      0x1A01):
            self.node.data_store.pop(index, None)
        self.consumer_last.clear()
        self.pending_rpdo.clear()
        for cob in list(self.rpdo_subscriptions):
            self.network.unsubscribe(cob, self.rpdo_subscriptions.pop(cob))
        self.last_rpdo = None
        self.node.nmt.stop_heartbeat()
        self.network.send_message(0x700 + self.id, [0])
        self.node.nmt._state = PRE_OPERATIONAL

    # -- PDOs ------------------------------------------------------------------------------------

    def resubscribe(self, n, cob_id):
        for cob, (cb_n, cb) in list(self.rpdo_subscriptions.items()):
            if cb_n == n:
                self.network.unsubscribe(cob, cb)
                del self.rpdo_subscriptions[cob]
        if not cob_id & 0x80000000:
            cob = cob_id & 0x7FF

            def callback(can_id, data, timestamp, n=n):
                if self.u8(0x1400 + n, 2) <= 240:
                    self.pending_rpdo[n] = bytes(data)  # synchronous: applied at the next SYNC
                    self.last_rpdo = time.monotonic_ns()
                else:
                    self.on_rpdo(n, data)

            self.rpdo_subscriptions[cob] = (n, callback)
            self.network.subscribe(cob, callback)

    def mapping(self, index):
        count = self.u8(index, 0)
        return [self.u32(index, s) for s in range(1, count + 1)]

    def on_rpdo(self, n, data):
        if self.nmt_state() != OPERATIONAL:
            return
        entries = self.mapping(0x1600 + n)
        if not entries:
            return
        values = {}
        at = 0
        for entry in entries:
            obj = entry >> 16
            fmt = self.mappable[obj][0]
            size = struct.calcsize(fmt)
            if at + size > len(data):
                return  # shorter than the mapping: not processed
            values[obj] = struct.unpack_from(fmt, data, at)[0]
            at += size
        with self.lock:
            self.counters["rpdos"] += 1
            self.last_rpdo = time.monotonic_ns()
            if 0x60FF in values:
                self.target = values[0x60FF]
            if 0x6060 in values:
                self.mode = values[0x6060]
            if 0x6040 in values:
                self.apply_controlword(values[0x6040])
            self.update_velocity()

    def send_tpdo(self, n):
        data = b""
        for entry in self.mapping(0x1A00 + n):
            v = self.value(entry >> 16)
            data += self.raw(entry >> 16, 0) if v is None else \
                struct.pack(self.mappable[entry >> 16][0], v)
        self.counters["tpdos"] += 1
        self.network.send_message(self.u32(0x1800 + n, 1) & 0x7FF, data)

    # -- CiA 402 ---------------------------------------------------------------------------------

    def apply_controlword(self, cw):
        self.counters["controlwords"] += 1
        cmd = command(cw, self.cw)
        self.cw = cw
        nxt = TRANSITIONS.get((self.state, cmd))
        if nxt is not None:
            if self.state == FAULT and cmd == "fault_reset":
                self.error_code = self.error_register = 0
                self.emcy(0, 0)
            self.state = nxt
        self.update_velocity()

    def update_velocity(self):
        self.velocity = self.target if self.state == ENABLED and self.mode == 3 else 0

    def emcy(self, code, register):
        self.counters["emcy"] += 1
        self.emcy_log.append(code)
        self.network.send_message(0x80 + self.id, struct.pack("<HB5s", code, register, b"\0" * 5))

    def fault(self, code):
        if self.state != FAULT:
            self.state = FAULT_REACTION
        self.error_code = code
        self.error_register |= 0x01 | {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}.get(code >> 12, 0)
        self.velocity = 0
        self.emcy(code, self.error_register)

    def quick_stop_input(self):
        if self.state == ENABLED:
            self.state = QUICK_STOP
        self.update_velocity()

    # -- heartbeat consumer, SYNC -----------------------------------------------------------

    def consumer_entries(self):
        """(sub-index, producer node, time ms) of the used 0x1016 entries."""
        if not self.has(0x1016, 0):
            return []
        out = []
        for sub in range(1, self.u8(0x1016, 0) + 1):
            if self.has(0x1016, sub):
                v = self.u32(0x1016, sub)
                if (v >> 16) & 0xFF and v & 0xFFFF:
                    out.append((sub, (v >> 16) & 0xFF, v & 0xFFFF))
        return out

    def on_producer_heartbeat(self, producer):
        now = time.monotonic_ns()
        with self.lock:
            for sub, node, _ in self.consumer_entries():
                if node == producer:
                    self.consumer_last[sub] = now

    def check_consumers(self, now):
        for sub, node, ms in self.consumer_entries():
            last = self.consumer_last.get(sub)
            if last is None or now - last <= ms * 1_000_000:
                continue
            self.counters["consumer_timeouts"] += 1
            self.consumer_silence_ms = (now - last) / 1e6
            self.consumer_last[sub] = None
            option = struct.unpack("<h", self.raw(0x6007, 0))[0] if self.has(0x6007) else 1
            if option == 1:
                self.fault(0x8130)
            else:
                self.error_register |= 0x10
                self.emcy(0x8130, self.error_register)
                if option == 2 and self.state in (READY, SWITCHED_ON, ENABLED, QUICK_STOP):
                    self.state = SWITCH_ON_DISABLED
                elif option == 3:
                    self.quick_stop_input()
                self.update_velocity()
            if self.nmt_state() == OPERATIONAL:
                self.node.nmt.state = "PRE-OPERATIONAL"  # 0x1029:1 = 0

    def on_sync(self, can_id, data, timestamp):
        with self.lock:
            if self.nmt_state() != OPERATIONAL:
                return
            self.counters["syncs"] += 1
            self.sync_count += 1
            for n, frame in list(self.pending_rpdo.items()):
                del self.pending_rpdo[n]
                self.on_rpdo(n, frame)
            for n in range(2):
                tt = self.u8(0x1800 + n, 2)
                if (1 <= tt <= 240 and not self.u32(0x1800 + n, 1) & 0x80000000
                        and self.u8(0x1A00 + n, 0) > 0 and self.sync_count % tt == 0):
                    self.send_tpdo(n)

    def step(self, now):
        """Integrates, settles, checks the RPDO deadline, sends TPDOs (under the lock)."""
        dt = 0 if self.last_step is None else now - self.last_step
        self.last_step = now
        total = self.remainder + self.velocity * min(dt, 10 * NS)
        q = trunc_div(total, NS)
        self.position = wrap32(self.position + q)
        self.remainder = total - q * NS
        if self.state == FAULT_REACTION:
            self.state = FAULT
            self.update_velocity()
        elif self.state == QUICK_STOP:
            self.state = SWITCH_ON_DISABLED
            self.update_velocity()
        self.check_consumers(now)
        if self.nmt_state() != OPERATIONAL:
            return
        rpdo1 = self.u32(0x1400, 1)
        deadline = self.u16(0x1400, 5) if self.has(0x1400, 5) else 0
        if (self.state == ENABLED and not rpdo1 & 0x80000000 and self.u8(0x1600, 0) > 0
                and deadline > 0 and self.last_rpdo is not None
                and now - self.last_rpdo > deadline * 1_000_000):
            self.counters["rpdo_timeouts"] += 1
            self.last_rpdo = None
            self.fault(EMCY_RPDO_TIMEOUT)
        sw = self.statusword()
        for n in range(2):
            if self.u32(0x1800 + n, 1) & 0x80000000 or self.u8(0x1A00 + n, 0) == 0:
                continue
            if self.u8(0x1800 + n, 2) <= 240:
                continue  # synchronous: on SYNC only
            timer = self.u16(0x1800 + n, 5) if self.has(0x1800 + n, 5) else 0
            maps_sw = any(e >> 16 == 0x6041 for e in self.mapping(0x1A00 + n))
            due = timer > 0 and now >= self.next_tpdo[n]
            changed = maps_sw and self.last_sw[n] != sw
            if due or changed:
                self.send_tpdo(n)
                self.last_sw[n] = sw
                self.next_tpdo[n] = now + max(timer, 1) * 1_000_000

    def snapshot(self):
        return {
            "node": self.id, "nmt": self.nmt_state(), "state": STATE_NAMES[self.state],
            "statusword": self.statusword(), "controlword": self.cw, "mode": self.mode,
            "target": self.target, "velocity": self.velocity, "position": self.position,
            "error_code": self.error_code, "heartbeat_ms": self.u16(0x1017, 0),
            "label": self.raw(0x2000, 0).decode(errors="replace") if self.has(0x2000) else None,
            "rpdo1_cob": self.u32(0x1400, 1), "tpdo1_map": self.mapping(0x1A00),
            "rpdo1_deadline": self.u16(0x1400, 5) if self.has(0x1400, 5) else None,
            "consumer": [[s, n, ms] for s, n, ms in self.consumer_entries()],
            "consumer_silence_ms": self.consumer_silence_ms,
            "emcy_log": list(self.emcy_log),
            "counters": dict(self.counters),
        }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("port")
    ap.add_argument("--left", type=int, default=2)
    ap.add_argument("--right", type=int, default=3)
    ap.add_argument("--positions", default="0,0")
    ap.add_argument("--bitrate", type=int, default=1000000)
    ap.add_argument("--eds", default=None)
    args = ap.parse_args()
    positions = [int(p) for p in args.positions.split(",")]

    network = canopen.Network()
    # python-can sleeps 2 s after opening an slcan port by default; a pty needs no settling.
    network.connect(interface="slcan", channel=args.port, bitrate=args.bitrate,
                    sleep_after_open=0.05)
    lock = threading.RLock()
    drives = [Drive(network, args.left, positions[0], lock, args.eds),
              Drive(network, args.right, positions[1], lock, args.eds)]
    by_id = {d.id: d for d in drives}
    for d in drives:
        d.boot()
    stop = threading.Event()

    def run():
        while not stop.is_set():
            now = time.monotonic_ns()
            with lock:
                for d in drives:
                    try:
                        d.step(now)
                    except Exception as e:  # keep serving; report on stderr
                        print(f"step error: {e!r}", file=sys.stderr, flush=True)
            time.sleep(0.001)

    stepper = threading.Thread(target=run, daemon=True)
    stepper.start()

    def state():
        with lock:
            return {str(d.id): d.snapshot() for d in drives}

    print("READY " + json.dumps(state()), flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "state":
            print("STATE " + json.dumps(state()), flush=True)
        elif words[0] == "fault" and len(words) == 3:
            with lock:
                by_id[int(words[1])].fault(int(words[2], 0))
            print("OK", flush=True)
        elif words[0] == "quickstop" and len(words) == 2:
            with lock:
                by_id[int(words[1])].quick_stop_input()
            print("OK", flush=True)
        elif words[0] == "quit":
            break
        else:
            print(f"ERROR unknown command {line.strip()!r}", flush=True)
    stop.set()
    stepper.join(timeout=1)
    print("STATE " + json.dumps(state()), flush=True)
    for d in drives:
        d.node.nmt.stop_heartbeat()
    network.disconnect()


if __name__ == "__main__":
    main()
