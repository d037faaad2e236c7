#!/usr/bin/env python3
"""python-canopen as the CANopen master of the plant emulator (CiA 408 valve) on a SocketCAN bus.

Runs inside the test VM (the host's python through `vm-host run`), against
`spoolbench-plant-emulator --profile cia408` on vcan0, a stack nobody of this project wrote driving
ours: NMT reset and boot-up, SDO reads of 0x1000, 0x1018 and the segmented 0x1008 against the EDS's
values, PDO configuration through python-canopen's pdo API (read, change the mapping, save, read
back), the master's heartbeat from python-can's broadcast manager (can-bcm), a short run of SYNC +
RPDO (control word, set-point) and TPDO (status word, actual value) checked against the valve's
physics, then the heartbeat stopped and the device's fault reaction (EMCY 0x8130) seen.

Writes everything it saw to --out (JSON; checks/check_canopen.py decodes the candump capture of the
same run against it) and prints one PASS/FAIL line per check; exit status 1 if one failed.
"""

import argparse
import json
import math
import queue
import sys
import time
import tomllib

import canopen

# CiA 408 status word bits 3-0 (canopen/src/cia408.rs, valve makers' manuals)
STATES = {0b0000: "NOT_READY", 0b1000: "INIT", 0b1001: "DISABLED", 0b1011: "HOLD",
          0b1111: "ACTIVE", 0b0001: "FAULT_DISABLED", 0b0011: "FAULT_HOLD", 0b0111: "FAULT_REACTION"}
CW_DISABLE, CW_ACTIVE = 0x0001, 0x0007
MASTER_NODE = 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--node", type=int, default=32)
    ap.add_argument("--eds", required=True)
    ap.add_argument("--plant", required=True, help="plant.example.toml: the valve's Table 2 parameters")
    ap.add_argument("--rate", type=float, default=100.0, help="control rate written to 0x1006, Hz")
    ap.add_argument("--timeout", type=float, default=2.0, help="SDO / boot-up / TPDO timeouts, s (TCG is slow)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    results = {"checks": [], "cycles": [], "rpdos": []}
    failed = []

    def check(name, ok, detail=""):
        results["checks"].append({"name": name, "ok": bool(ok), "detail": str(detail)})
        print(f"{'PASS' if ok else 'FAIL'} {name}{': ' + str(detail) if detail else ''}", flush=True)
        if not ok:
            failed.append(name)

    t0 = time.time()
    net = canopen.Network()
    net.connect(interface="socketcan", channel=a.channel)
    node = net.add_node(a.node, a.eds)
    node.sdo.RESPONSE_TIMEOUT = a.timeout
    od = node.object_dictionary
    try:
        # --- NMT: reset, boot-up ---------------------------------------------------------------
        node.nmt.state = "RESET"
        try:
            node.nmt.wait_for_bootup(5 * a.timeout)
            check("boot-up after NMT reset node", True, f"{time.time() - t0:.2f} s")
            results["boot_up"] = True
        except canopen.nmt.NmtError as e:
            check("boot-up after NMT reset node", False, e)
            results["boot_up"] = False
            raise SystemExit(1)

        # --- SDO reads against the EDS ------------------------------------------------------------
        dt = node.sdo[0x1000].raw
        check("0x1000 device type = EDS default", dt == od[0x1000].default, f"0x{dt:08X}")
        ident = [node.sdo[0x1018][s].raw for s in range(1, 5)]
        want = [od[0x1018][s].default for s in range(1, 5)]
        check("0x1018 identity subs 1-4 = EDS defaults", ident == want, [f"0x{v:08X}" for v in ident])
        name = node.sdo[0x1008].raw
        check("0x1008 device name (segmented upload) = EDS default",
              name == od[0x1008].default and len(name.encode()) > 4, repr(name))
        results["sdo"] = {"device_type": dt, "identity": ident, "name": name}

        # --- PDO configuration through python-canopen's pdo API -------------------------------------
        node.tpdo.read()
        node.rpdo.read()
        before = [(v.index, v.subindex, v.length) for v in node.tpdo[1].map]
        results["tpdo1_before"] = before
        check("TPDO1 read from the device: the EDS default mapping (status word)",
              before == [(0x6041, 0, 16)], before)
        t = node.tpdo[1]
        t.clear()
        t.add_variable(0x6041)
        t.add_variable(0x6301, 1)
        t.trans_type = 1
        t.event_timer = 0
        t.enabled = True
        r = node.rpdo[1]
        r.clear()
        r.add_variable(0x6040)
        r.add_variable(0x6300, 1)
        r.trans_type = 1
        r.event_timer = 1000  # the device's watchdog on our commands, ms
        r.enabled = True
        node.tpdo.save()
        node.rpdo.save()
        # read back from the device, over SDO
        node.tpdo[1].read(from_od=False)
        node.rpdo[1].read(from_od=False)
        tmap = [(v.index, v.subindex, v.length) for v in node.tpdo[1].map]
        rmap = [(v.index, v.subindex, v.length) for v in node.rpdo[1].map]
        results["tpdo1"] = {"cob_id": node.tpdo[1].cob_id, "trans_type": node.tpdo[1].trans_type, "map": tmap}
        results["rpdo1"] = {"cob_id": node.rpdo[1].cob_id, "trans_type": node.rpdo[1].trans_type,
                            "event_timer": node.rpdo[1].event_timer, "map": rmap}
        check("TPDO1 saved and read back: status word + actual value 0x6301 sub 1, synchronous",
              tmap == [(0x6041, 0, 16), (0x6301, 1, 16)] and node.tpdo[1].trans_type == 1
              and node.tpdo[1].enabled, results["tpdo1"])
        check("RPDO1 saved and read back: control word + set-point 0x6300 sub 1, synchronous, 1 s timer",
              rmap == [(0x6040, 0, 16), (0x6300, 1, 16)] and node.rpdo[1].trans_type == 1
              and node.rpdo[1].event_timer == 1000 and node.rpdo[1].enabled, results["rpdo1"])

        period_us = round(1e6 / a.rate)
        node.sdo[0x1006].raw = period_us
        node.sdo[0x1017].raw = 100
        node.sdo[0x1016][1].raw = (MASTER_NODE << 16) | 500
        node.sdo[0x6042].raw = 1  # set-point via the bus
        node.sdo[0x6043].raw = 1  # spool open loop: the set-point is the pilot drive
        check("0x1006 read back", node.sdo[0x1006].raw == period_us, f"{period_us} us")

        # --- the master's heartbeat from the broadcast manager (can-bcm) -----------------------------
        hb = net.send_periodic(0x700 + MASTER_NODE, [0x05], 0.1)
        time.sleep(0.3)

        # --- start ---------------------------------------------------------------------------------
        node.nmt.state = "OPERATIONAL"
        state = None
        deadline = time.time() + 5 * a.timeout
        while time.time() < deadline:
            state = node.nmt.wait_for_heartbeat(5 * a.timeout)
            if state == "OPERATIONAL":
                break
        check("heartbeat (0x1017 = 100 ms) reports OPERATIONAL", state == "OPERATIONAL", state)

        # --- a short run: SYNC, TPDO in, RPDO out ----------------------------------------------------
        tpdos = queue.Queue()
        node.tpdo[1].add_callback(lambda m: tpdos.put([v.raw for v in m.map]))
        plan = [(CW_DISABLE, 100)] * 6 + [(CW_ACTIVE, 100)] * 15 + [(CW_ACTIVE, -100)] * 15
        period = 1.0 / a.rate
        for k, (cw, sp) in enumerate(plan):
            t_k = time.time()
            net.sync.transmit()
            try:
                sw, av = tpdos.get(timeout=a.timeout)
            except queue.Empty:
                check(f"TPDO after SYNC {k}", False, "none within the timeout")
                raise SystemExit(1)
            results["cycles"].append({"k": k, "status_word": sw, "actual_value": av,
                                      "state": STATES.get(sw & 0xF, "?")})
            r.map[0].raw = cw
            r.map[1].raw = sp
            r.transmit()
            results["rpdos"].append({"k": k, "control_word": cw, "set_point": sp})
            time.sleep(max(0.0, period - (time.time() - t_k)))
        cyc = results["cycles"]
        av = [c["actual_value"] for c in cyc]
        states = [c["state"] for c in cyc]
        # RPDO(k) acts at SYNC(k+1): ACTIVE is first sent in cycle 6, so TPDO(7) reports ACTIVE
        # and the set-point is in force from t_7: TPDO(7) still at rest, TPDO(8) moved
        check("DISABLED: no motion whatever the set-point (TPDO 0-7 at 0)",
              all(x == 0 for x in av[:8]), av[:8])
        check("the state follows the RPDO at the next SYNC (INIT, DISABLED x6, then ACTIVE from TPDO 7)",
              states[0] == "INIT" and states[1:7] == ["DISABLED"] * 6 and all(s == "ACTIVE" for s in states[7:]),
              states)
        rising = av[8:22]
        check("+100 (0.061 V) in force for cycles 7-21: the spool rises every cycle",
              all(b > c for b, c in zip(rising[1:], rising[:-1])) and rising[0] > 0, rising)
        falling = av[22:]
        check("-100 in force from cycle 22: it falls every cycle after", 
              all(b < c for b, c in zip(falling[1:], falling[:-1])), falling)
        # the speed the physics says: y' = k_t sqrt(P_s - P_r) / A * u (the valve's velocity gain,
        # Table 2; the spring's load pressure at 2 mm is 1.6 % of P_s), u = 100 * 10 V / 16384
        with open(a.plant, "rb") as f:
            p = tomllib.load(f)["plant"]["params"]
        kv = p["flow_gain"] * math.sqrt(p["supply_pa"] - p["return_pa"]) / p["area_m2"]
        u = 100 * 10.0 / 16384
        step_m = 0.006 / 16384  # actual value 100 % = 6 mm
        want = kv * u * period / step_m
        incs = [b - c for b, c in zip(av[9:21], av[8:20])]
        mean = sum(incs) / len(incs)
        check("its speed is the valve's velocity gain times the pilot (within 10 %)",
              abs(mean - want) <= 0.1 * want, f"{mean:.1f} counts/cycle, physics {want:.1f}")
        results["physics"] = {"velocity_gain_m_s_v": kv, "counts_per_cycle": mean, "expected": want}

        # --- the master's heartbeat stops: the device's fault reaction ----------------------------------
        hb.stop()
        deadline = time.time() + 10 * a.timeout
        got = None
        while time.time() < deadline and got is None:
            got = next((e for e in node.emcy.log if e.code == 0x8130), None)
            time.sleep(0.05)
        check("master heartbeat stopped: the device sends EMCY 0x8130", got is not None,
              f"code 0x{got.code:04X} register 0x{got.register:02X}" if got else "none")
        net.sync.transmit()
        try:
            sw, av_last = tpdos.get(timeout=a.timeout)
            st = STATES.get(sw & 0xF, "?")
        except queue.Empty:
            st = "no TPDO"
        check("... and its status word is a FAULT state", st.startswith("FAULT"), st)
        results["emcys"] = [{"code": e.code, "register": e.register} for e in node.emcy.log]
    finally:
        results["failed"] = failed
        results["elapsed_s"] = time.time() - t0
        with open(a.out, "w") as f:
            json.dump(results, f, indent=1)
        net.disconnect()
    print(f"python-canopen master: {len(results['checks']) - len(failed)} passed, {len(failed)} failed "
          f"in {results['elapsed_s']:.1f} s", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
