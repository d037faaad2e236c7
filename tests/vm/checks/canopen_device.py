#!/usr/bin/env python3
"""python-canopen as a CiA 408 valve or a CiA 401 I/O module (the DEVICE) on SocketCAN, for our master.

Runs inside the test VM (the host's python through `vm-host run`, tests/vm/canopen-device-guest.sh).
The object dictionary, the SDO server and the heartbeat producer are python-canopen's own
(`canopen.LocalNode` built from our shipped EDS); this script adds what a LocalNode does not do by
itself:

- NMT: python-canopen's NmtSlave takes an NMT reset into INITIALISING and stays there (its
  heartbeat then repeats 0x00, a boot-up, every period). Here a reset node clears the dictionary to
  the EDS defaults (reset communication: 0x1000-0x1FFF only), sends the boot-up once and enters
  PRE-OPERATIONAL (its heartbeat from 0x1017 as the master writes it);
- PDOs: at NMT start the RPDO1/TPDO1 records the master wrote over SDO are read back from the
  LocalNode's own dictionary with python-canopen's pdo API; an RPDO received is kept and applied at
  the next SYNC (CiA 301 synchronous RPDO), and each SYNC sends TPDO1 from the dictionary's values;
- the CiA 408 device state machine, control word 0x6040 -> status word 0x6041: NOT_READY (reset) ->
  INIT (self-test done) -> DISABLED / HOLD / ACTIVE as the control word's D, H, M bits ask, the
  FAULT states (FAULT_REACTION for one SYNC, then FAULT_DISABLED, or FAULT_HOLD with D and H)
  and the fault reset on a rising edge of R; the same rules as canopen/src/cia408.rs;
- the spool: a first-order lag, actual value 0x6301:1 += (target - actual) (1 - exp(-T / tau)),
  T from 0x1006, target = the set-point 0x6300:1 when ACTIVE, the hold set-point 0x6314:1 in HOLD,
  0 otherwise (a stand-in for a spool, not the paper's valve: enough to close a loop over);
- faults: the master's heartbeat (0x1016 sub 1) missing for its consumer time gives EMCY 0x8130
  and the fault reaction; `--fault-at-sync N --fault-run R` an internal fault (EMCY 0xFF01) at
  SYNC N of the R-th run (NMT start).

With `--profile cia401` it is a CiA 401 I/O module instead (`Module`, a LocalNode from
cia401_io.eds): no device state machine; an RPDO writes the analog outputs 0x6411 sub n (applied
at the next SYNC), and each analog input 0x6401 sub n is a first-order lag (the same tau) of output
n, as if the LVDT conditioner on input n read the spool the pilot amplifier on output n drives; the
master's heartbeat lost sets every output to 0 with EMCY 0x8130.

Not done: the RPDO event timer (0x1400 sub 5) is stored but not supervised, the SYNC counter
(0x1019) is not sent, 0x604F (local) is stored but not acted on.

On SIGTERM it writes what it saw and did to --out (JSON: SDO writes, NMT commands, state changes,
SYNCs, RPDOs received and applied, TPDOs sent, EMCYs) and exits 0.
"""

import argparse
import json
import math
import signal
import struct
import sys
import threading
import time

import canopen

STATE_BITS = {"NOT_READY": 0b0000, "INIT": 0b1000, "DISABLED": 0b1001, "HOLD": 0b1011, "ACTIVE": 0b1111,
              "FAULT_DISABLED": 0b0001, "FAULT_HOLD": 0b0011, "FAULT_REACTION": 0b0111}
CW_D, CW_H, CW_M, CW_R = 1, 2, 4, 8
NMT_START, NMT_STOP, NMT_PREOP, NMT_RESET_NODE, NMT_RESET_COMM = 1, 2, 0x80, 0x81, 0x82
EMCY_HEARTBEAT, EMCY_INTERNAL = 0x8130, 0xFF01


def commanded(word):
    """The non-fault state the control word's D, H, M bits ask for (CiA 408)."""
    if not word & CW_D:
        return "INIT"
    if not word & CW_H:
        return "DISABLED"
    return "ACTIVE" if word & CW_M else "HOLD"


class Valve:
    """The LocalNode and the behaviour around it; every callback runs in python-can's notifier
    thread or the supervision thread, hence the lock."""

    def __init__(self, a):
        self.a = a
        self.lock = threading.RLock()
        self.net = canopen.Network()
        self.node = canopen.LocalNode(a.node, a.eds)
        self.od = self.node.object_dictionary
        self.log = {"sdo_writes": [], "nmt": [], "states": [], "tpdos": [], "rpdos_received": [],
                    "rpdos_applied": 0, "syncs": 0, "syncs_ignored": 0, "emcys": [], "errors": []}
        self.state = "NOT_READY"
        self.last_cw = 0
        self.fault_present = False
        self.pending_rpdo = None
        self.actual = 0.0  # the spool, in raw counts (16384 = 100 %)
        self.sync_k = 0  # SYNCs since the last NMT start
        self.run_n = 0  # NMT starts so far: the master's runs
        self.master_hb_s = None  # last heartbeat of the consumed master, host clock
        self.stop = threading.Event()

    # --- the dictionary ---------------------------------------------------------------------
    def raw(self, index, sub=0):
        var = self.od[index] if sub == 0 and isinstance(self.od[index], canopen.objectdictionary.ODVariable) \
            else self.od[index][sub]
        return var.decode_raw(self.node.get_data(index, sub))

    def put(self, index, sub, value):
        var = self.od[index] if sub == 0 and isinstance(self.od[index], canopen.objectdictionary.ODVariable) \
            else self.od[index][sub]
        self.node.data_store.setdefault(index, {})[sub] = var.encode_raw(value)

    def set_state(self, state, why):
        if state != self.state:
            self.log["states"].append({"t": time.time(), "from": self.state, "to": state, "why": why,
                                       "run": self.run_n, "sync": self.sync_k})
            self.state = state
        self.put(0x6041, 0, STATE_BITS[self.state])

    def on_control_word(self, word, via):
        """0x6040 written (SDO or an RPDO at its SYNC): the CiA 408 transitions."""
        rising_r = word & CW_R and not self.last_cw & CW_R
        self.last_cw = word
        s = self.state
        if s in ("NOT_READY", "FAULT_REACTION"):
            return
        if s in ("FAULT_DISABLED", "FAULT_HOLD"):
            if rising_r and not self.fault_present:
                self.set_state("HOLD" if s == "FAULT_HOLD" else "DISABLED", f"fault reset (R edge, {via})")
            else:
                # in a fault the drive may be held, never made active
                self.set_state("FAULT_HOLD" if word & (CW_D | CW_H) == CW_D | CW_H else "FAULT_DISABLED",
                               f"control word 0x{word:04X} in a fault ({via})")
            return
        self.set_state(commanded(word), f"control word 0x{word:04X} ({via})")

    def raise_fault(self, code, why):
        self.fault_present = True
        self.node.emcy.send(code, 0x01 | 0x80)
        self.log["emcys"].append({"t": time.time(), "code": code, "why": why, "run": self.run_n,
                                  "sync": self.sync_k})
        if self.state not in ("NOT_READY", "FAULT_REACTION", "FAULT_DISABLED", "FAULT_HOLD"):
            self.set_state("FAULT_REACTION", why)

    # --- NMT ----------------------------------------------------------------------------------
    def on_nmt(self, can_id, data, timestamp):
        if len(data) != 2:
            return
        cmd, target = data[0], data[1]
        if target not in (0, self.a.node):
            return
        with self.lock:
            self.log["nmt"].append({"t": time.time(), "command": cmd})
            nmt = self.node.nmt
            if cmd in (NMT_RESET_NODE, NMT_RESET_COMM):
                self.reset(application=cmd == NMT_RESET_NODE)
            elif cmd == NMT_START:
                self.start()
                nmt.send_command(cmd)
            elif cmd in (NMT_STOP, NMT_PREOP):
                nmt.send_command(cmd)

    def reset(self, application):
        """NMT reset: the dictionary back to the EDS (communication objects only for a reset
        communication), the boot-up, PRE-OPERATIONAL with the heartbeat of 0x1017."""
        nmt = self.node.nmt
        nmt.stop_heartbeat()
        if application:
            self.node.data_store.clear()
            self.last_cw, self.fault_present, self.actual = 0, False, 0.0
            self.set_state("NOT_READY", "NMT reset node")
        else:
            for index in [i for i in self.node.data_store if 0x1000 <= i <= 0x1FFF]:
                del self.node.data_store[index]
        self.pending_rpdo = None
        self.master_hb_s = None
        nmt.send_command(NMT_RESET_NODE)  # state INITIALISING: python-canopen sends the boot-up
        nmt.send_command(NMT_PREOP)  # INITIALISING -> PRE-OPERATIONAL starts the 0x1017 heartbeat
        if self.state == "NOT_READY" and not self.fault_present:
            self.set_state("INIT", "self-test passed")

    def start(self):
        """NMT start: the PDO records as the master wrote them, read with python-canopen's pdo
        API from the LocalNode's own dictionary."""
        self.node.tpdo.read(from_od=False)
        self.node.rpdo.read(from_od=False)
        t, r = self.node.tpdo[1], self.node.rpdo[1]
        self.log["tpdo1"] = {"cob_id": t.cob_id, "trans_type": t.trans_type, "enabled": t.enabled,
                             "map": [(v.index, v.subindex, v.length) for v in t.map]}
        self.log["rpdo1"] = {"cob_id": r.cob_id, "trans_type": r.trans_type, "enabled": r.enabled,
                             "map": [(v.index, v.subindex, v.length) for v in r.map]}
        if self.on_rpdo not in r.callbacks:
            r.add_callback(self.on_rpdo)
        self.sync_k = 0
        self.run_n += 1

    def on_master_heartbeat(self, can_id, data, timestamp):
        with self.lock:
            self.master_hb_s = time.time()

    # --- PDOs and SYNC ----------------------------------------------------------------------------
    def on_rpdo(self, pdo_map):
        with self.lock:
            values = {(v.index, v.subindex): v.raw for v in pdo_map.map}
            self.log["rpdos_received"].append({"run": self.run_n, "sync": self.sync_k, "data": bytes(pdo_map.data).hex(),
                                               "values": [[i, s, x] for (i, s), x in values.items()]})
            self.pending_rpdo = values

    def on_sync(self, can_id, data, timestamp):
        with self.lock:
            if self.node.nmt.state != "OPERATIONAL":
                self.log["syncs_ignored"] += 1
                return
            k = self.sync_k
            self.log["syncs"] += 1
            if self.state == "FAULT_REACTION":  # the spool is at its fail-safe position now
                self.set_state("FAULT_HOLD" if self.last_cw & (CW_D | CW_H) == CW_D | CW_H else "FAULT_DISABLED",
                               "fault reaction done")
            if (self.a.fault_at_sync is not None and k == self.a.fault_at_sync
                    and self.run_n == self.a.fault_run):
                self.raise_fault(EMCY_INTERNAL, f"--fault-at-sync {k} --fault-run {self.run_n}")
            if self.pending_rpdo is not None:  # a synchronous RPDO acts at the next SYNC
                for (index, sub), value in self.pending_rpdo.items():
                    self.put(index, sub, value)
                self.pending_rpdo = None
                self.log["rpdos_applied"] += 1
                self.on_control_word(self.raw(0x6040), f"RPDO at SYNC {k}")
            self.put(0x6301, 1, int(round(self.actual)))
            self.send_tpdo(k, lambda values: {"status_word": self.raw(0x6041), "actual_value": self.raw(0x6301, 1)})
            self.step()
            self.sync_k += 1

    def send_tpdo(self, k, record):
        """TPDO1 from the dictionary's values of its mapping, if it is synchronous, then logged
        with `record(values)`'s fields (after: the master waits for the frame)."""
        t = self.node.tpdo[1]
        if t.enabled and t.trans_type is not None and 1 <= t.trans_type <= 240:
            values = [self.raw(v.index, v.subindex) for v in t.map]
            for v, x in zip(t.map, values):
                v.raw = x
            t.transmit()
            self.log["tpdos"].append({"run": self.run_n, "sync": k, "data": bytes(t.data).hex(), **record(values)})

    def step(self):
        """The spool over one communication cycle (0x1006) with the set-point now in force."""
        period_s = self.raw(0x1006) / 1e6
        target = {"ACTIVE": self.raw(0x6300, 1), "HOLD": self.raw(0x6314, 1),
                  "FAULT_HOLD": self.raw(0x6314, 1)}.get(self.state, 0)
        if period_s > 0:
            self.actual += (target - self.actual) * (1.0 - math.exp(-period_s / self.a.tau_s))
            self.actual = max(-32768.0, min(32767.0, self.actual))

    # --- SDO writes ---------------------------------------------------------------------------
    def on_sdo_write(self, index, subindex, od, data):
        with self.lock:
            value = od.decode_raw(data)
            self.log["sdo_writes"].append({"t": time.time(), "run": self.run_n, "index": index, "sub": subindex,
                                           "value": value.hex() if isinstance(value, bytes) else value})
            if index == 0x6040:
                # stored after the callbacks: apply it with the value written
                self.node.data_store.setdefault(index, {})[subindex] = bytes(data)
                self.on_control_word(struct.unpack("<H", data)[0], "SDO")

    # --- supervision of the master's heartbeat (0x1016 sub 1) -------------------------------------
    def supervise(self):
        while not self.stop.wait(0.05):
            with self.lock:
                if self.node.nmt.state != "OPERATIONAL" or self.fault_present:
                    continue
                consumer = self.raw(0x1016, 1)
                timeout_s = (consumer & 0xFFFF) / 1000.0
                master = (consumer >> 16) & 0x7F
                if not timeout_s or not master:
                    continue
                if self.master_hb_s is None:
                    self.net.subscribe(0x700 + master, self.on_master_heartbeat)
                    self.master_hb_s = time.time()  # armed from now: CiA 301 starts at the first
                elif time.time() - self.master_hb_s > timeout_s:
                    self.raise_fault(EMCY_HEARTBEAT, f"heartbeat of node {master} lost for {timeout_s} s")

    def run(self):
        self.net.connect(interface=self.a.interface, channel=self.a.channel)
        self.net.add_node(self.node)
        # our NMT slave instead of python-canopen's (see the module's doc)
        self.net.unsubscribe(0, self.node.nmt.on_command)
        self.net.subscribe(0, self.on_nmt)
        self.net.subscribe(0x080, self.on_sync)
        self.node.add_write_callback(self.on_sdo_write)
        sup = threading.Thread(target=self.supervise, daemon=True)
        sup.start()
        with self.lock:
            self.reset(application=True)  # power-on: the boot-up
        print(f"python device: node {self.a.node} up on {self.a.channel} (LocalNode from {self.a.eds})", flush=True)
        done = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: done.set())
        signal.signal(signal.SIGINT, lambda *_: done.set())
        while not done.wait(0.2):
            pass
        self.stop.set()
        with self.lock:
            self.log["final_state"] = self.state
            self.log["nmt_state"] = self.node.nmt.state
            self.node.nmt.stop_heartbeat()
            with open(self.a.out, "w") as f:
                json.dump(self.log, f, indent=1)
        self.net.disconnect()
        print(f"python device: {self.log['syncs']} SYNCs, {len(self.log['tpdos'])} TPDOs, "
              f"{len(self.log['rpdos_received'])} RPDOs received, {self.log['rpdos_applied']} applied, "
              f"{len(self.log['sdo_writes'])} SDO writes, state {self.state}", flush=True)


class Module(Valve):
    """A CiA 401 module: analog outputs 0x6411 sub n in, analog inputs 0x6401 sub n out, input n
    a first-order lag of output n (raw counts); no CiA 408 state machine (its state is logged
    only: NOT_READY / INIT / OPERATING)."""

    OUTPUTS, INPUTS = 0x6411, 0x6401

    def __init__(self, a):
        super().__init__(a)
        self.inputs = {}  # sub -> the lagged raw value

    def set_state(self, state, why):
        if state != self.state:
            self.log["states"].append({"t": time.time(), "from": self.state, "to": state, "why": why,
                                       "run": self.run_n, "sync": self.sync_k})
            self.state = state

    def on_control_word(self, word, via):
        pass  # a module has no control word

    def reset(self, application):
        super().reset(application)
        if application:
            self.inputs = {}

    def raise_fault(self, code, why):
        super().raise_fault(code, why)
        for sub in self.outputs():
            self.put(self.OUTPUTS, sub, 0)  # the module's fail-safe: every output at 0

    def outputs(self):
        return [v.subindex for v in self.node.rpdo[1].map if v.index == self.OUTPUTS]

    def on_sync(self, can_id, data, timestamp):
        with self.lock:
            if self.node.nmt.state != "OPERATIONAL":
                self.log["syncs_ignored"] += 1
                return
            k = self.sync_k
            self.log["syncs"] += 1
            if self.pending_rpdo is not None and not self.fault_present:
                for (index, sub), value in self.pending_rpdo.items():
                    self.put(index, sub, value)
                self.log["rpdos_applied"] += 1
            self.pending_rpdo = None
            t = self.node.tpdo[1]
            for v in t.map:
                if v.index == self.INPUTS:
                    self.put(v.index, v.subindex, int(round(self.inputs.get(v.subindex, 0.0))))
            self.send_tpdo(k, lambda values: {"inputs": values})
            self.set_state("OPERATING", "NMT operational")
            self.step()
            self.sync_k += 1

    def step(self):
        """Each input over one communication cycle towards its output (input n follows output n)."""
        period_s = self.raw(0x1006) / 1e6
        if period_s <= 0:
            return
        gain = 1.0 - math.exp(-period_s / self.a.tau_s)
        for sub in self.outputs():
            x = self.inputs.get(sub, 0.0)
            self.inputs[sub] = max(-32768.0, min(32767.0, x + (self.raw(self.OUTPUTS, sub) - x) * gain))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=("cia408", "cia401"), default="cia408",
                    help="a CiA 408 valve (the default) or a CiA 401 I/O module (give its EDS)")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--interface", default="socketcan", help="python-can interface (virtual: a host-side check)")
    ap.add_argument("--node", type=int, default=32)
    ap.add_argument("--eds", required=True)
    ap.add_argument("--tau-ms", dest="tau_ms", type=float, default=1000.0,
                    help="the spool's time constant (first-order lag of the set-point), ms")
    ap.add_argument("--fault-at-sync", dest="fault_at_sync", type=int, default=None,
                    help="an internal fault (EMCY 0xFF01) at this SYNC (0-based) of run --fault-run")
    ap.add_argument("--fault-run", dest="fault_run", type=int, default=1,
                    help="the run (1-based count of NMT starts) --fault-at-sync acts in")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    a.tau_s = a.tau_ms / 1000.0
    (Module if a.profile == "cia401" else Valve)(a).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
