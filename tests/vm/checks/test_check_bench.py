#!/usr/bin/env python3
"""Shows that check_bench.py fails when the capture and the MCAP disagree: copies a run
directory that passed, damages its candump log in one way at a time, and expects a named FAIL.

Usage: test_check_bench.py RUN_DIR --dbc DBC --spoolbench BIN
Exit status 0 when every damaged copy was caught, 1 otherwise.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CHECKER = Path(__file__).with_name("check_bench.py")
LINE = re.compile(r"^(\(\d+\.\d+\) \S+ )([0-9A-F]{3})#([0-9A-F]*)$")


def frame_lines(lines: list[str], can_id: str) -> list[int]:
    return [i for i, line in enumerate(lines) if (m := LINE.match(line)) and m.group(2) == can_id]


def drop_feedback(lines: list[str]) -> list[str]:
    i = frame_lines(lines, "181")[len(frame_lines(lines, "181")) // 2]
    return lines[:i] + lines[i + 1 :]


def move_feedback_position(lines: list[str]) -> list[str]:
    """One ValveFeedback's Position +1 LSB (bytes 3..5, little endian); CRC left as it was."""
    i = frame_lines(lines, "181")[len(frame_lines(lines, "181")) // 2]
    m = LINE.match(lines[i])
    data = bytearray(bytes.fromhex(m.group(3)))
    pos = int.from_bytes(data[3:6], "little") + 1
    data[3:6] = (pos & 0xFFFFFF).to_bytes(3, "little")
    out = list(lines)
    out[i] = f"{m.group(1)}181#{data.hex().upper()}"
    return out


def swap_syncs(lines: list[str]) -> list[str]:
    syncs = frame_lines(lines, "080")
    a, b = syncs[len(syncs) // 2], syncs[len(syncs) // 2 + 1]
    out = list(lines)
    out[a], out[b] = lines[b], lines[a]
    return out


CASES = [
    ("a ValveFeedback missing from the capture", drop_feedback, "per identifier"),
    ("a ValveFeedback position changed by 0.1 um", move_feedback_position, "ValveFeedback.Position"),
    ("two Syncs swapped", swap_syncs, "per identifier"),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--dbc", required=True)
    ap.add_argument("--spoolbench", required=True)
    args = ap.parse_args()
    lines = (args.run_dir / "candump.log").read_text().splitlines()
    caught = 0
    for what, damage, expected in CASES:
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp) / args.run_dir.name
            shutil.copytree(args.run_dir, d)
            (d / "candump.log").write_text("\n".join(damage(lines)) + "\n")
            p = subprocess.run([sys.executable, str(CHECKER), str(d), "--dbc", args.dbc, "--spoolbench", args.spoolbench],
                               capture_output=True, text=True, timeout=300)
            fails = [line for line in p.stdout.splitlines() if " FAIL " in line]
            ok = p.returncode == 1 and any(expected in line for line in fails)
            caught += ok
            print(f"{'PASS' if ok else 'FAIL'} damaged capture ({what}) rejected: status {p.returncode}, "
                  f"{len(fails)} FAIL lines" + (f", first: {fails[0].split(' FAIL ', 1)[1][:120]}" if fails else ""))
    print(f"check_bench self-test: {caught} of {len(CASES)} damaged captures caught")
    return 0 if caught == len(CASES) else 1


if __name__ == "__main__":
    sys.exit(main())
