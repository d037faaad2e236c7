#!/usr/bin/env python3
"""Host-side checks of the python-canopen master run in the VM (tests/vm/canopen.sh).

Decodes the candump capture of vcan0 with the EDS's mapping as the device reported it (the PDO
records python-canopen read back, the data types of python-canopen's import of the same EDS) and
compares it with what the master saw and sent (master.json), then reads the emulator's exit
counters. One PASS/FAIL line per check; exit status 1 if one failed.
"""

import argparse
import json
import re
import struct
import sys

import canopen

LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3,8})#([0-9A-Fa-f]*)\s*$")
FORMATS = {  # CiA 301 data type -> little-endian struct format
    0x0002: "<b", 0x0003: "<h", 0x0004: "<i", 0x0005: "<B", 0x0006: "<H", 0x0007: "<I",
}


def frames(path):
    out = []
    with open(path) as f:
        for line in f:
            m = LINE.match(line.strip())
            if m:
                out.append((float(m[1]), int(m[3], 16), bytes.fromhex(m[4])))
    return out


def decode(data, mapping, od):
    """A PDO's values by its mapping [(index, sub, bits)], each typed by the EDS."""
    vals, off = [], 0
    for index, sub, bits in mapping:
        var = od[index] if sub == 0 and not hasattr(od[index], "subindices") else od[index][sub]
        fmt = FORMATS[var.data_type]
        n = bits // 8
        vals.append(struct.unpack(fmt, data[off:off + n])[0])
        off += n
    if off != len(data):
        raise ValueError(f"{len(data)} bytes for a mapping of {off}")
    return vals


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--eds", required=True)
    ap.add_argument("--node", type=int, default=32)
    a = ap.parse_args()
    failed = []

    def check(name, ok, detail=""):
        print(f"{'PASS' if ok else 'FAIL'} {name}{': ' + str(detail) if detail else ''}")
        if not ok:
            failed.append(name)

    master = json.load(open(f"{a.run_dir}/master.json"))
    cap = frames(f"{a.run_dir}/candump.log")
    od = canopen.import_od(a.eds, a.node)
    n = a.node
    check("capture parsed", len(cap) > 0, f"{len(cap)} frames")
    check("the master's checks in the VM", not master.get("failed") and master.get("checks"),
          f"{len(master.get('checks', []))} checks, failed: {master.get('failed')}")
    ids = [c[1] for c in cap]
    reset = next((i for i, c in enumerate(cap) if c[1] == 0 and c[2] == bytes([0x81, n])), None)
    check("NMT reset node (000#81..) in the capture", reset is not None)
    boot = next((i for i, c in enumerate(cap)
                 if reset is not None and i > reset and c[1] == 0x700 + n and c[2] == b"\x00"), None)
    check("boot-up (7xx#00) after it", boot is not None,
          f"{cap[boot][0] - cap[reset][0]:.3f} s after the reset" if boot is not None else "none")
    # 0x1008 answered segmented: an initiate-upload answer without the expedited bit, then segments
    rx = [c[2] for c in cap if c[1] == 0x580 + n]
    init = [d for d in rx if len(d) == 8 and d[0] >> 5 == 2 and d[1:4] == bytes([0x08, 0x10, 0])]
    check("0x1008 answered as a segmented upload", init and not init[0][0] & 0x02,
          init[0].hex() if init else "no answer")
    segs = [d for d in rx if len(d) == 8 and d[0] >> 5 == 0]
    check("... in upload segments", len(segs) >= 5, f"{len(segs)} segments")

    tmap = [tuple(e) for e in master["tpdo1"]["map"]]
    rmap = [tuple(e) for e in master["rpdo1"]["map"]]
    tpdo_id, rpdo_id = master["tpdo1"]["cob_id"], master["rpdo1"]["cob_id"]
    check("PDO COB-IDs are the predefined set", (tpdo_id, rpdo_id) == (0x180 + n, 0x200 + n),
          f"0x{tpdo_id:03X} 0x{rpdo_id:03X}")
    # the run: from the first SYNC after start, each SYNC's TPDO and the RPDO after it
    start = next((i for i, c in enumerate(cap) if c[1] == 0 and c[2] == bytes([0x01, n])), None)
    check("NMT start in the capture", start is not None)
    run = cap[start:] if start is not None else []
    tpdos = [decode(c[2], tmap, od) for c in run if c[1] == tpdo_id]
    rpdos = [decode(c[2], rmap, od) for c in run if c[1] == rpdo_id]
    syncs = [c for c in run if c[1] == 0x080]
    seen = [[c["status_word"], c["actual_value"]] for c in master["cycles"]]
    sent = [[r["control_word"], r["set_point"]] for r in master["rpdos"]]
    check("every TPDO in the capture decodes (EDS mapping) to what the master saw, in order",
          tpdos[:len(seen)] == seen and len(tpdos) >= len(seen), f"{len(tpdos)} TPDOs, master saw {len(seen)}")
    check("every RPDO in the capture decodes to what the master sent, in order",
          rpdos == sent, f"{len(rpdos)} RPDOs, master sent {len(sent)}")
    check("one TPDO per SYNC", len(tpdos) == len(syncs), f"{len(tpdos)} TPDOs, {len(syncs)} SYNCs")
    order_ok = True
    for i, c in enumerate(run):
        if c[1] == tpdo_id:
            prev = [x[1] for x in run[:i] if x[1] in (0x080, tpdo_id)]
            order_ok &= bool(prev) and prev[-1] == 0x080
    check("each TPDO follows its SYNC", order_ok)
    hb_master = [c for c in cap if c[1] == 0x701]
    check("the master's heartbeat (can-bcm periodic send) is on the bus", len(hb_master) >= 3,
          f"{len(hb_master)} frames")
    emcy = [c for c in cap if c[1] == 0x80 + n]
    codes = [struct.unpack("<H", c[2][:2])[0] for c in emcy if len(c[2]) == 8]
    check("the device's EMCY 0x8130 (heartbeat lost) is on the bus", 0x8130 in codes,
          [f"0x{x:04X}" for x in codes])
    last_hb = max((c[0] for c in hb_master), default=0)
    first_emcy = min((c[0] for c in emcy if struct.unpack("<H", c[2][:2])[0] == 0x8130), default=0)
    check("... 0.5 s or more after the master's last heartbeat (0x1016 = 500 ms)",
          first_emcy - last_hb >= 0.45, f"{first_emcy - last_hb:.3f} s")
    try:
        stats = json.load(open(f"{a.run_dir}/emulator-stats.json"))
        cycles = len(master["cycles"])
        check("emulator counters: one run, each SYNC integrated, RPDOs applied, the heartbeat loss",
              stats["runs"] == 1 and stats["cycles_integrated"] == len(syncs) - 1
              and stats["rpdo_cycles"] == cycles and stats["heartbeat_losses"] == 1
              and stats["mode_refusals"] == 0 and stats["period_refusals"] == 0,
              {k: stats[k] for k in ("runs", "cycles_integrated", "rpdo_cycles", "heartbeat_losses",
                                     "syncs", "tpdos_sent", "emcys_sent")})
    except (OSError, KeyError, ValueError) as e:
        check("emulator counters", False, e)
    print(f"check_canopen: {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
