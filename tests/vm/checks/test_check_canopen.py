#!/usr/bin/env python3
"""The checks of check_canopen.py can fail: damaged copies of a passing run's capture (one TPDO's
actual value moved by one count, one RPDO dropped, the boot-up after the reset dropped) must each
fail with the matching FAIL line. Exit status 1 if a damaged copy passes."""

import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent


def damaged(run, name, edit):
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f"check-canopen-{name}-"))
    for f in ("master.json", "emulator-stats.json", "candump.log"):
        shutil.copy(run / f, tmp / f)
    lines = (tmp / "candump.log").read_text().splitlines(keepends=True)
    (tmp / "candump.log").write_text("".join(edit(lines)))
    return tmp


def first(lines, pattern, after=None):
    start = 0 if after is None else next(i for i, l in enumerate(lines) if re.search(after, l))
    return next(i for i, l in enumerate(lines) if i > start and re.search(pattern, l))


def bump_tpdo(lines, tpdo):
    i = first(lines, rf" {tpdo:03X}#", after=r" 000#01")
    head, data = lines[i].rstrip("\n").split("#")
    b = bytearray.fromhex(data)
    b[2] = (b[2] + 1) % 256  # the actual value's low byte
    lines[i] = f"{head}#{b.hex().upper()}\n"
    return lines


def main():
    run = pathlib.Path(sys.argv[1])
    args = sys.argv[2:]
    node = 32
    if "--node" in args:
        node = int(args[args.index("--node") + 1])
    cases = [
        ("tpdo-value", lambda l: bump_tpdo(l, 0x180 + node), "FAIL every TPDO in the capture decodes"),
        ("rpdo-lost", lambda l: l[:first(l, rf" {0x200 + node:03X}#")] + l[first(l, rf" {0x200 + node:03X}#") + 1:],
         "FAIL every RPDO in the capture decodes"),
        ("no-boot-up", lambda l: l[:first(l, rf" {0x700 + node:03X}#00$", after=r" 000#81")]
         + l[first(l, rf" {0x700 + node:03X}#00$", after=r" 000#81") + 1:], "FAIL boot-up"),
    ]
    bad = 0
    for name, edit, want in cases:
        d = damaged(run, name, edit)
        r = subprocess.run([sys.executable, str(HERE / "check_canopen.py"), str(d), *args],
                           capture_output=True, text=True)
        ok = r.returncode == 1 and any(l.startswith(want) for l in r.stdout.splitlines())
        print(f"{'PASS' if ok else 'FAIL'} damaged capture ({name}) is rejected with '{want}'")
        bad += not ok
        shutil.rmtree(d)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
