#!/usr/bin/env python3
"""The checks of check_canopen_device.py can fail: damaged copies of a passing run's outputs (one
TPDO's actual value in the capture moved by one count, one bring-up SDO write the device never
received, the fault run's EMCY 0xFF01 gone from the capture, one actual value of the second valve
of the two-valve run changed, one analog input of the CiA 401 module changed) must each
fail with the matching FAIL line. Usage: test_check_canopen_device.py RUN_DIR ARGS... (the
arguments check_canopen_device.py takes after RUN_DIR). Exit status 1 if a damaged copy passes."""

import json
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
FILES = ("device.json", "candump.log", "exit-status.txt", "plain.mcap", "plain-status.json",
         "fault.mcap", "fault-status.json", "device2.json", "two.mcap", "two-status.json",
         "module.json", "module.mcap", "module-status.json")


def damaged(run, name, edit_capture=None, edit_device=None, edit_device2=None, edit_module=None):
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f"check-canopen-device-{name}-"))
    for f in FILES:
        shutil.copy(run / f, tmp / f)
    if edit_capture:
        lines = (tmp / "candump.log").read_text().splitlines(keepends=True)
        (tmp / "candump.log").write_text("".join(edit_capture(lines)))
    if edit_device:
        dev = json.loads((tmp / "device.json").read_text())
        edit_device(dev)
        (tmp / "device.json").write_text(json.dumps(dev))
    if edit_device2:
        dev = json.loads((tmp / "device2.json").read_text())
        edit_device2(dev)
        (tmp / "device2.json").write_text(json.dumps(dev))
    if edit_module:
        dev = json.loads((tmp / "module.json").read_text())
        edit_module(dev)
        (tmp / "module.json").write_text(json.dumps(dev))
    return tmp


def bump_tpdo(lines, tpdo):
    i = next(i for i, line in enumerate(lines) if re.search(rf" {tpdo:03X}#", line))
    head, data = lines[i].rstrip("\n").split("#")
    b = bytearray.fromhex(data)
    b[2] = (b[2] + 1) % 256  # the actual value's low byte
    lines[i] = f"{head}#{b.hex().upper()}\n"
    return lines


def drop_sdo_write(dev):
    # the first run's 0x1006 write (its bring-up)
    i = next(i for i, w in enumerate(dev["sdo_writes"]) if w["run"] == 0 and w["index"] == 0x1006)
    del dev["sdo_writes"][i]


def bump_actual_value(dev):
    # the second valve's 5th TPDO of its one run, as if another position had been sent
    dev["tpdos"][[t["run"] for t in dev["tpdos"]].index(1) + 4]["actual_value"] += 1


def bump_module_input(dev):
    # the module's 5th TPDO: analog input 2 one count off, as if the LVDT had read another spool
    dev["tpdos"][[t["run"] for t in dev["tpdos"]].index(1) + 4]["inputs"][1] += 1


def main():
    run = pathlib.Path(sys.argv[1])
    args = sys.argv[2:]
    node = int(args[args.index("--node") + 1]) if "--node" in args else 32
    emcy = f"{0x80 + node:03X}"
    cases = [
        ("tpdo-value", dict(edit_capture=lambda lines: bump_tpdo(lines, 0x180 + node)),
         "FAIL capture: every TPDO decodes"),
        ("sdo-write-lost", dict(edit_device=drop_sdo_write),
         "FAIL plain: the device received each transcript write"),
        ("no-fault-emcy", dict(edit_capture=lambda lines: [x for x in lines if f" {emcy}#01FF" not in x]),
         "FAIL capture: the device's EMCYs"),
        ("two-valves-axis1", dict(edit_device2=bump_actual_value),
         f"FAIL two: axis 1's /control position is node {node + 1}'s actual value"),
        ("module-input2", dict(edit_module=bump_module_input),
         "FAIL module: axis 1's /control position is analog input 2"),
    ]
    bad = 0
    for name, edits, want in cases:
        d = damaged(run, name, **edits)
        r = subprocess.run([sys.executable, str(HERE / "check_canopen_device.py"), str(d), *args],
                           capture_output=True, text=True)
        ok = r.returncode == 1 and any(line.startswith(want) for line in r.stdout.splitlines())
        print(f"{'PASS' if ok else 'FAIL'} damaged copy ({name}) is rejected with '{want}'")
        bad += not ok
        shutil.rmtree(d)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
