#!/usr/bin/env python3
"""Host-side checks of our master against python-canopen's device in the VM (tests/vm/canopen-device.sh).

Reads what came back: the daemon's MCAP of each run ("plain", "fault"), its last GET /status,
the python device's own record (device.json: the SDO writes it received, its NMT commands, state
changes, every SYNC, RPDO and TPDO) and the candump capture of vcan0. Checks what the code
reports, never a timing: the bring-up transcript is complete, every value read back equal to the
one written and each write received by the device as logged; the device events and the run's
end; the /control records against the TPDOs the device sent (cycles with a TPDO counted; misses
are reported, not asserted zero); the fault run's EMCY, fault event, latched safe state and safe
commands; the capture decoded with the EDS's mapping (the PDO records as the device read them
after our master wrote them, the data types of python-canopen's import of the EDS) equal to what
the device sent and received. The run "two" drives two such devices (nodes N and N + 1) as the
two spools of one valve under one SYNC: both brought up (each transcript named by its node), each
axis's /control from its own device's TPDOs, both made safe at the end; the run "module" drives
the same script as a CiA 401 I/O module (a channel pair per spool). One PASS/FAIL/NOTE line per
check; exit status 1 if one failed.
"""

import argparse
import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import canopen
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_bench import read_mcap  # noqa: E402  (the same MCAP reader as the bench's checks)
from check_canopen import decode, frames  # noqa: E402  (candump parser, EDS-typed PDO decoding)

SDO_LINE = re.compile(r'^node (\d+): SDO 0x([0-9A-F]{4})(?: sub (\d+))? .*: wrote (\S+), (?:read back (\S+)|write-only)$')
SYNC = 0x080


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--eds", required=True, type=Path)
    ap.add_argument("--node", type=int, default=32)
    ap.add_argument("--module-node", dest="module_node", type=int, default=40)
    ap.add_argument("--module-eds", dest="module_eds", required=True, type=Path)
    ap.add_argument("--spoolbench", required=True)
    ap.add_argument("--rate", type=float, required=True, help="the runs' rate, Hz")
    ap.add_argument("--fault-at-sync", dest="fault_at_sync", type=int, required=True)
    a = ap.parse_args()
    failed = []

    def check(name, ok, detail=""):
        print(f"{'PASS' if ok else 'FAIL'} {name}{': ' + str(detail) if detail else ''}", flush=True)
        if not ok:
            failed.append(name)

    def note(text):
        print(f"NOTE {text}", flush=True)

    d = a.run_dir
    n = a.node
    tpdo_id, rpdo_id, emcy_id = 0x180 + n, 0x200 + n, 0x80 + n
    dev = json.loads((d / "device.json").read_text())
    exits = dict(w.split("=", 1) for w in (d / "exit-status.txt").read_text().split())
    check("the daemons and the python devices exit 0 on SIGTERM",
          exits == {"daemon": "0", "device": "0", "daemon2": "0", "device2": "0", "daemon3": "0", "module": "0"},
          exits)
    check("the device read its PDO records as our master wrote them (python-canopen pdo API)",
          dev.get("tpdo1", {}).get("map") == [[0x6041, 0, 16], [0x6301, 1, 16]]
          and dev.get("rpdo1", {}).get("map") == [[0x6040, 0, 16], [0x6300, 1, 16]]
          and dev["tpdo1"]["trans_type"] == 1 and dev["rpdo1"]["trans_type"] == 1
          and (dev["tpdo1"]["cob_id"], dev["rpdo1"]["cob_id"]) == (tpdo_id, rpdo_id),
          {"tpdo1": dev.get("tpdo1"), "rpdo1": dev.get("rpdo1")})
    sha = hashlib.sha256(a.eds.read_bytes()).hexdigest()

    for run_n, name in ((1, "plain"), (2, "fault")):
        mcap = d / f"{name}.mcap"
        status = json.loads((d / f"{name}-status.json").read_text())["last_result"]
        rep = json.loads(subprocess.run([a.spoolbench, "report", str(mcap), "--format", "json-full"],
                                        check=True, capture_output=True, text=True).stdout)
        run = read_mcap(mcap)
        check(f"{name}: the MCAP is complete", rep["complete"], rep.get("completeness"))
        # the fault run's end is the relay's to decide (latched safe state): reported, not asserted
        check(f"{name}: the run ended ({status['end_reason']}), the core alive",
              (status["end_reason"] == "completed" or name == "fault") and not status["core_lost"],
              status["end_reason"])
        device = rep.get("device") or {}
        check(f"{name}: the log records profile cia408 and the EDS's SHA-256 (= the shipped file's)",
              device.get("profile") == "cia408" and device.get("eds_sha256") == sha,
              f"{device.get('eds')} {device.get('eds_sha256')}")
        texts = [e["text"] for e in device.get("events", [])]
        codes = [e["code"] for e in device.get("events", [])]
        # --- the bring-up: NMT reset, boot-up, the SDO transcript, NMT start --------------------
        check(f"{name}: NMT reset node and the boot-up in the device events",
              any("NMT reset node" in t for t in texts) and any("boot-up, pre-operational" in t for t in texts))
        written = transcript_checks(check, name, texts, n)
        objs = {(i, s) for i, s, _ in written}
        want = {(0x1005, 0), (0x1006, 0), (0x1017, 0), (0x1016, 1), (0x1400, 1), (0x1400, 2), (0x1600, 1),
                (0x1600, 2), (0x1800, 1), (0x1800, 2), (0x1A00, 1), (0x1A00, 2), (0x6042, 0), (0x6043, 0),
                (0x6040, 0)}
        check(f"{name}: the transcript covers 0x1005, 0x1006, 0x1016, 0x1017, RPDO1/TPDO1 records and "
              "mappings, 0x6042, 0x6043, 0x6040", want <= objs, sorted(want - objs))
        p1006 = [v for i, s, v in written if i == 0x1006]
        check(f"{name}: 0x1006 = the run's period", p1006 == [round(1e6 / a.rate)], f"{p1006} us")
        got = [(w["index"], w["sub"], w["value"]) for w in dev["sdo_writes"] if w.get("run") == run_n - 1]
        it = iter(got)
        check(f"{name}: the device received each transcript write with its value, in order",
              all(any(g == w for g in it) for w in written), f"device got {len(got)} writes before this run's start")
        # the first write after this run's NMT start (the next run's bring-up follows it)
        closing = [(w["index"], w["sub"], w["value"]) for w in dev["sdo_writes"] if w.get("run") == run_n][:1]
        check(f"{name}: the run's end disabled the valve by SDO (0x6040 = D)", closing == [(0x6040, 0, 1)], closing)
        end_steps = [t for t in texts if t.startswith("end of run: ")]
        check(f"{name}: the end-of-run steps are in the run's own log (the SDO write of 0x6040 done, "
              "NMT pre-operational last)",
              "end of run: SDO write 0x6040 sub 0: done" in end_steps
              and end_steps[-1].endswith(": NMT enter pre-operational"), end_steps)
        check(f"{name}: status word read as DISABLED, NMT start, device_ready",
              any("(DISABLED); NMT start" in t for t in texts) and "device_ready" in codes)
        # --- the run: SYNC, TPDO -> /control, RPDO ----------------------------------------------
        tpdos = [t for t in dev["tpdos"] if t["run"] == run_n]
        rpdos = [r for r in dev["rpdos_received"] if r["run"] == run_n]
        tx = [f for dirn, f in run.frames if dirn == 1]
        rx = [f for dirn, f in run.frames if dirn == 0]
        syncs = sum(1 for f in tx if f.can_id == SYNC)
        check(f"{name}: one TPDO from the device per SYNC of ours", syncs == len(tpdos) and syncs > 0,
              f"{syncs} SYNCs logged, {len(tpdos)} TPDOs sent")
        m_tpdo = [f.data.hex() for f in rx if f.can_id == tpdo_id]
        check(f"{name}: the TPDOs logged are the device's, in order (all, or all but the last: after the run)",
              m_tpdo == [t["data"] for t in tpdos[:len(m_tpdo)]] and len(m_tpdo) >= len(tpdos) - 1,
              f"{len(m_tpdo)} logged of {len(tpdos)}")
        m_rpdo = [f.data.hex() for f in tx if f.can_id == rpdo_id]
        check(f"{name}: the RPDOs the device received are ours, in order",
              [r["data"] for r in rpdos] == m_rpdo and m_rpdo, f"{len(m_rpdo)} sent, {len(rpdos)} received")
        step_m = 0.006 / 16384
        fresh = [c for c in run.control if not c.stale]
        exact = late = other = 0
        for c in fresh:
            raw = round(c.position_m / step_m)
            if abs(c.position_m - raw * step_m) > 1e-12:
                other += 1
            elif c.cycle < len(tpdos) and tpdos[c.cycle]["actual_value"] == raw:
                exact += 1
            elif 0 < c.cycle <= len(tpdos) and tpdos[c.cycle - 1]["actual_value"] == raw:
                late += 1
            else:
                other += 1
        check(f"{name}: /control position_m is the device's actual value (100 % = 6 mm) of that cycle's TPDO",
              other == 0 and exact > 0,
              f"{exact} of {len(fresh)} fresh cycles equal TPDO k, {late} TPDO k-1, {other} neither")
        note(f"{name}: {len(run.control)} cycles logged of {status['cycles_expected']}, {len(fresh)} with a TPDO "
             f"({rep['cycles']['stale']} stale), {status['late_feedback']} late, {status['missed_feedback']} "
             f"missed, {status['overruns']} overruns, {status['safe_commands']} safe commands, verdict "
             f"{status['verdict']}")
        states = [s for s in dev["states"] if s["run"] == run_n]
        if name == "plain":
            check(f"{name}: the device went ACTIVE on our control word and no fault was raised in the run",
                  any(s["to"] == "ACTIVE" for s in states)
                  and not any(e["run"] == run_n and e["code"] == 0xFF01 for e in dev["emcys"])
                  and not any(c in ("fault", "device_lost") for c in codes),
                  [(s["to"], s["why"]) for s in states])
        else:
            check(f"{name}: the device's EMCY 0xFF01 is a fault event and the safe state is latched",
                  any(c == "fault" and "EMCY 0xFF01" in t for c, t in zip(codes, texts))
                  and any(e["code"] == "safe_state" and "device's supervision" in e["text"] for e in mcap_events(mcap)),
                  [t for c, t in zip(codes, texts) if c in ("fault", "device_lost")])
            after = [r for r in rpdos if r["sync"] > a.fault_at_sync + 1]
            check(f"{name}: after the fault every RPDO is the safe command (set-point 0, no M bit)",
                  after and all(int(r["data"][4:8], 16) == 0 and not int(r["data"][0:2], 16) & 4 for r in after),
                  f"{len(after)} RPDOs after SYNC {a.fault_at_sync + 1}")
            fault_tp = [t for t in tpdos if t["sync"] > a.fault_at_sync]
            check(f"{name}: the device reports a FAULT state from SYNC {a.fault_at_sync + 1} on",
                  fault_tp and all(t["status_word"] & 0xF in (0b0001, 0b0011, 0b0111) for t in fault_tp))
        emcys = [f"0x{e['code']:04X} ({e['why']})" for e in dev["emcys"] if e["run"] == run_n]
        note(f"{name}: device EMCYs {emcys or 'none'}; states {[s['to'] for s in states]}")

    # --- the capture, decoded with the EDS's mapping ------------------------------------------------
    cap = frames(d / "candump.log")
    od = canopen.import_od(str(a.eds), n)
    tmap = [tuple(e) for e in dev["tpdo1"]["map"]]
    rmap = [tuple(e) for e in dev["rpdo1"]["map"]]
    c_tp = [decode(data, tmap, od) for _, cid, data in cap if cid == tpdo_id]
    c_rp = [decode(data, rmap, od) for _, cid, data in cap if cid == rpdo_id]
    check("capture: every TPDO decodes (EDS mapping) to the status word and actual value the device sent",
          c_tp == [[t["status_word"], t["actual_value"]] for t in dev["tpdos"]], f"{len(c_tp)} TPDOs")
    check("capture: every RPDO decodes to what the device received",
          c_rp == [[v for _, _, v in r["values"]] for r in dev["rpdos_received"]], f"{len(c_rp)} RPDOs")
    c_sync = sum(1 for _, cid, _ in cap if cid == SYNC)
    check("capture: every SYNC reached the device", c_sync == dev["syncs"] + dev["syncs_ignored"],
          f"{c_sync} in the capture, device {dev['syncs']} + {dev['syncs_ignored']} outside OPERATIONAL")
    resets = [i for i, (_, cid, data) in enumerate(cap) if cid == 0 and data == bytes([0x81, n])]
    boots = [i for i, (_, cid, data) in enumerate(cap) if cid == 0x700 + n and data == b"\x00"]
    check("capture: a boot-up after each NMT reset node (one per run: plain, fault, two) and the power-on one",
          len(resets) == 3 and len(boots) == 4 and all(any(b > r for b in boots) for r in resets),
          f"{len(resets)} resets, {len(boots)} boot-ups")
    c_emcy = [data[:2][::-1].hex() for _, cid, data in cap if cid == emcy_id]
    check("capture: the device's EMCYs", len(c_emcy) == len(dev["emcys"]), c_emcy)
    check_two(a, check, note, dev, sha, cap)
    check_module(a, check, note, cap)
    print(f"check_canopen_device: {len(failed)} failed")
    return 1 if failed else 0


def transcript_checks(check, name, texts, n):
    """The bring-up's SDO transcript of node `n` in the run's device notes (not the end of a run's
    "end of run: SDO write ..."): every line parses and names node n, every value read back equals
    the value written. Returns the writes, (index, sub, value) in order."""
    lines = [SDO_LINE.match(t) for t in texts if re.match(r"node \d+: SDO ", t)]
    check(f"{name}: every SDO transcript line parses, each naming node {n}",
          all(lines) and lines and all(int(m[1]) == n for m in lines if m), f"{len(lines)} lines")
    lines = [m for m in lines if m]
    unequal = [m[0] for m in lines if m[5] is not None and int(m[5], 0) != int(m[4], 0)]
    check(f"{name}: every value read back equals the value written", not unequal, unequal or f"{len(lines)} writes")
    return [(int(m[2], 16), int(m[3] or 0), int(m[4], 0)) for m in lines]


def run_log_checks(a, check, name, profile, sha):
    """The checks every fault-free run's log gets: the MCAP complete, the run completed with its
    core alive, the profile and the EDS's SHA-256 recorded, no fault and no device lost. Returns
    the run's status, its MCAP read and its device notes' texts."""
    status = json.loads((a.run_dir / f"{name}-status.json").read_text())["last_result"]
    mcap = a.run_dir / f"{name}.mcap"
    rep = json.loads(subprocess.run([a.spoolbench, "report", str(mcap), "--format", "json-full"],
                                    check=True, capture_output=True, text=True).stdout)
    check(f"{name}: the MCAP is complete", rep["complete"], rep.get("completeness"))
    check(f"{name}: the run completed, the core alive",
          status["end_reason"] == "completed" and not status["core_lost"], status["end_reason"])
    device = rep.get("device") or {}
    check(f"{name}: the log records profile {profile} and the EDS's SHA-256",
          device.get("profile") == profile and device.get("eds_sha256") == sha, device.get("eds"))
    texts = [e["text"] for e in device.get("events", [])]
    codes = [e["code"] for e in device.get("events", [])]
    check(f"{name}: no fault and no device lost", not any(c in ("fault", "device_lost") for c in codes),
          [t for c, t in zip(codes, texts) if c in ("fault", "device_lost")])
    return status, read_mcap(mcap), texts


def check_two(a, check, note, dev, sha, cap):
    """The run "two": node N (its third run) and node N + 1 (its first), one valve each, axis hp
    (slot 0) and lp (slot 1) under one SYNC."""
    d, name = a.run_dir, "two"
    devs = {a.node: (dev, 3), a.node + 1: (json.loads((d / "device2.json").read_text()), 1)}
    status, run, texts = run_log_checks(a, check, name, "cia408", sha)
    tx = [f for dirn, f in run.frames if dirn == 1]
    rx = [f for dirn, f in run.frames if dirn == 0]
    syncs = sum(1 for f in tx if f.can_id == SYNC)
    step_m = 0.006 / 16384
    for slot, (n, (dv, run_n)) in enumerate(devs.items()):
        lines = [SDO_LINE.match(t) for t in texts if t.startswith(f"node {n}: SDO ")]
        lines = [m for m in lines if m]
        written = [(int(m[2], 16), int(m[3] or 0), int(m[4], 0)) for m in lines]
        unequal = [m[0] for m in lines if m[5] is not None and int(m[5], 0) != int(m[4], 0)]
        check(f"{name}: node {n}: its own SDO transcript, every value read back equal",
              len(lines) >= 15 and not unequal, unequal or f"{len(lines)} writes")
        got = [(w["index"], w["sub"], w["value"]) for w in dv["sdo_writes"] if w.get("run") == run_n - 1]
        it = iter(got)
        check(f"{name}: node {n}: the device received each of its transcript's writes, in order",
              all(any(g == w for g in it) for w in written))
        check(f"{name}: node {n}: NMT reset, boot-up, status word DISABLED, NMT start, and the run's end "
              "(NMT pre-operational)",
              any(t == f"node {n}: NMT reset node, boot-up awaited within 5000 ms" for t in texts)
              and any(t.startswith(f"node {n}: status word") and t.endswith("(DISABLED); NMT start") for t in texts)
              and f"end of run: node {n}: NMT enter pre-operational" in texts,
              [t for t in texts if t.startswith(f"node {n}:") or f"node {n}:" in t][:6])
        check(f"{name}: node {n}: the device read its PDO records as our master wrote them",
              (dv["tpdo1"]["cob_id"], dv["rpdo1"]["cob_id"]) == (0x180 + n, 0x200 + n)
              and dv["tpdo1"]["map"] == [[0x6041, 0, 16], [0x6301, 1, 16]], dv.get("tpdo1"))
        tpdos = [t for t in dv["tpdos"] if t["run"] == run_n]
        rpdos = [r for r in dv["rpdos_received"] if r["run"] == run_n]
        check(f"{name}: node {n}: one TPDO per SYNC of ours", syncs == len(tpdos) and syncs > 0,
              f"{syncs} SYNCs, {len(tpdos)} TPDOs")
        m_rpdo = [f.data.hex() for f in tx if f.can_id == 0x200 + n]
        check(f"{name}: node {n}: the RPDOs it received are ours, in order",
              [r["data"] for r in rpdos] == m_rpdo and m_rpdo, f"{len(m_rpdo)} sent, {len(rpdos)} received")
        m_tpdo = [f.data.hex() for f in rx if f.can_id == 0x180 + n]
        check(f"{name}: node {n}: the TPDOs logged are its own, in order",
              m_tpdo == [t["data"] for t in tpdos[:len(m_tpdo)]] and len(m_tpdo) >= len(tpdos) - 1)
        fresh = [c for c in run.control if c.axis == slot and not c.stale]
        exact = sum(1 for c in fresh if c.cycle < len(tpdos)
                    and abs(c.position_m - tpdos[c.cycle]["actual_value"] * step_m) < 1e-12)
        check(f"{name}: axis {slot}'s /control position is node {n}'s actual value of that cycle",
              fresh and exact == len(fresh), f"{exact} of {len(fresh)} fresh cycles")
        states = [s["to"] for s in dv["states"] if s["run"] == run_n]
        check(f"{name}: node {n} went ACTIVE on our control word", "ACTIVE" in states, states)
        c_tp = [data.hex() for _, cid, data in cap if cid == 0x180 + n]
        check(f"{name}: capture: node {n}'s TPDOs are the ones it sent",
              c_tp[-len(tpdos):] == [t["data"] for t in tpdos] if tpdos else False, f"{len(c_tp)} in the capture")
    note(f"{name}: {len(run.control)} /control records of {status['cycles_expected']} cycles x 2 axes, "
         f"{status['late_feedback']} late, {status['missed_feedback']} missed, verdict {status['verdict']}")


def check_module(a, check, note, cap):
    """The run "module": python canopen as a CiA 401 I/O module at node M, axis i on analog input
    0x6401 sub i + 1 and output 0x6411 sub i + 1, the bench's default calibration (+-10 V on
    +-32767 counts, the LVDT at 1 mm/V)."""
    d, name, n = a.run_dir, "module", a.module_node
    dev = json.loads((d / "module.json").read_text())
    sha = hashlib.sha256(a.module_eds.read_bytes()).hexdigest()
    status, run, texts = run_log_checks(a, check, name, "cia401", sha)
    written = transcript_checks(check, name, texts, n)
    got = [(w["index"], w["sub"], w["value"]) for w in dev["sdo_writes"] if w.get("run") == 0]
    it = iter(got)
    check(f"{name}: the module received each transcript write with its value, in order",
          all(any(g == w for g in it) for w in written))
    check(f"{name}: the module read its PDO records as our master wrote them (both channel pairs)",
          dev["tpdo1"]["map"] == [[0x6401, 1, 16], [0x6401, 2, 16]]
          and dev["rpdo1"]["map"] == [[0x6411, 1, 16], [0x6411, 2, 16]]
          and (dev["tpdo1"]["cob_id"], dev["rpdo1"]["cob_id"]) == (0x180 + n, 0x200 + n),
          {"tpdo1": dev.get("tpdo1"), "rpdo1": dev.get("rpdo1")})
    tx = [f for dirn, f in run.frames if dirn == 1]
    rx = [f for dirn, f in run.frames if dirn == 0]
    syncs = sum(1 for f in tx if f.can_id == SYNC)
    tpdos = [t for t in dev["tpdos"] if t["run"] == 1]
    rpdos = [r for r in dev["rpdos_received"] if r["run"] == 1]
    check(f"{name}: one TPDO from the module per SYNC of ours", syncs == len(tpdos) and syncs > 0,
          f"{syncs} SYNCs, {len(tpdos)} TPDOs")
    m_rpdo = [f.data.hex() for f in tx if f.can_id == 0x200 + n]
    check(f"{name}: the RPDOs the module received are ours, in order",
          [r["data"] for r in rpdos] == m_rpdo and m_rpdo, f"{len(m_rpdo)} sent, {len(rpdos)} received")
    check(f"{name}: the loop drove both outputs",
          all(any(v[2] != 0 for r in rpdos for v in r["values"] if v[1] == sub) for sub in (1, 2)),
          f"{len(rpdos)} RPDOs")
    m_tpdo = [f.data.hex() for f in rx if f.can_id == 0x180 + n]
    check(f"{name}: the TPDOs logged are the module's, in order",
          m_tpdo == [t["data"] for t in tpdos[:len(m_tpdo)]] and len(m_tpdo) >= len(tpdos) - 1)
    step_m = 10.0 / 32767 * 1e-3
    for axis in (0, 1):
        fresh = [c for c in run.control if c.axis == axis and not c.stale]
        exact = sum(1 for c in fresh if c.cycle < len(tpdos)
                    and round(c.position_m / step_m) == tpdos[c.cycle]["inputs"][axis]
                    and abs(c.position_m - tpdos[c.cycle]["inputs"][axis] * step_m) < 1e-12)
        check(f"{name}: axis {axis}'s /control position is analog input {axis + 1} of that cycle's TPDO",
              fresh and exact == len(fresh), f"{exact} of {len(fresh)} fresh cycles")
    closing = [(w["index"], w["sub"], w["value"]) for w in dev["sdo_writes"] if w.get("run") == 1][:2]
    check(f"{name}: the run's end put both outputs at 0 V by SDO, then NMT pre-operational",
          closing == [(0x6411, 1, 0), (0x6411, 2, 0)]
          and f"end of run: node {n}: NMT enter pre-operational" in texts, closing)
    c_tp = [data.hex() for _, cid, data in cap if cid == 0x180 + n]
    check(f"{name}: capture: the module's TPDOs are the ones it sent", c_tp == [t["data"] for t in dev["tpdos"]],
          f"{len(c_tp)} in the capture")
    note(f"{name}: {len(run.control)} /control records of {status['cycles_expected']} cycles x 2 axes, "
         f"{status['late_feedback']} late, {status['missed_feedback']} missed, verdict {status['verdict']}")


def mcap_events(path):
    """Every /events record of the run (code, text, cycle): the relay's own (safe state, ...)
    beside the device's, which `spoolbench report` lists."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [{"code": m.code, "text": m.text, "cycle": m.cycle}
                for _s, _c, _m, m in reader.iter_decoded_messages(topics=["/events"])]


if __name__ == "__main__":
    sys.exit(main())
