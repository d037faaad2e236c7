#!/usr/bin/env python3
"""Host-side checks of one bench run that came back from the VM (tests/vm/bench.sh).

Reads a run directory written by tests/vm/bench-guest.sh (run.mcap, candump.log, status.json,
exit-status.txt, daemon.log, emulator-stats.json) and checks, with tools independent of our Rust
code where possible (python `mcap` + `mcap-ros2-support`, `cantools`):

1. processes: daemon and emulator exited 0 on SIGTERM, the core printed its summary
   ("Completed"), the run completed with every cycle logged;
2. frames: the candump capture equals the MCAP's /can/frames frame for frame (id, data, order);
3. decoding: cantools decodes every bench frame of the capture with spoolbench.dbc, and the
   decoded ValveFeedback.Position of cycle k equals /control's measured position of cycle k;
4. metrics: `spoolbench report --format json` of the MCAP equals `spoolbench sim` for the same
   case, controller, rate, delay and duration, bit for bit when no frame was late;
5. (--fault) foreign frames: the flood reached the daemon, was logged, ignored and counted.

Prints one line per check ("PASS ..."/"FAIL ..."/"NOTE ..."), a JSON summary with --summary,
exits 1 when a check failed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import cantools
import cantools.logreader
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

# Identifiers the bench (daemon) sends; everything else on the bus reaches its socket.
SYNC_ID = 0x080
FEEDBACK_ID = 0x181
PILOT_ID = 0x201
CYCLE_CONFIG_ID = 0x601  # the run's rate, sent by the bench before its first Sync
BENCH_TX_IDS = {SYNC_ID, PILOT_ID, CYCLE_CONFIG_ID}
# Metrics fields of `spoolbench sim --format json` rows compared with the run's.
METRIC_FIELDS = ("max_err_pct", "rms_err_pct", "max_abs_err_m", "dist_est_err_pct", "stable")
# The DBC's Position resolution (can-protocol/src/scale.rs: 0.1 um).
POSITION_LSB_M = 1e-7


class Checks:
    """Collects results; each check prints one line."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.failed: list[str] = []
        self.passed: list[str] = []
        self.notes: list[str] = []
        self.facts: dict[str, object] = {}

    def ok(self, cond: bool, what: str) -> bool:
        line = f"[{self.label}] {'PASS' if cond else 'FAIL'} {what}"
        print(line, flush=True)
        (self.passed if cond else self.failed).append(what)
        return cond

    def timing(self, cond: bool, what: str, strict: bool) -> bool:
        """A check that depends on the guest keeping wall-clock deadlines: a failure only with
        --exact, otherwise a NOTE (the emulated guest on a busy host misses deadlines)."""
        if cond or strict:
            return self.ok(cond, what)
        self.note(f"(timing, not failed without --exact) {what}")
        return cond

    def note(self, what: str) -> None:
        print(f"[{self.label}] NOTE {what}", flush=True)
        self.notes.append(what)


@dataclass(frozen=True)
class Frame:
    can_id: int
    data: bytes

    def __str__(self) -> str:
        return f"{self.can_id:03X}#{self.data.hex().upper()}"


def die(msg: str) -> None:
    print(f"check_bench: error: {msg}", file=sys.stderr)
    sys.exit(2)


CANDUMP_TIME = re.compile(r"^\((\d+)\.(\d{6})\)")


def read_candump(path: Path) -> tuple[list[Frame], list[int]]:
    """The capture, parsed by cantools' own candump log reader (any unparsable line is an
    error), and each frame's kernel receive time, us since the epoch (from the line itself:
    cantools turns it into a datetime)."""
    frames = []
    times_us = []
    with path.open() as f:
        for n, (line, parsed) in enumerate(cantools.logreader.Parser(f).iterlines(keep_unknowns=True), 1):
            m = CANDUMP_TIME.match(line)
            if parsed is None or m is None:
                die(f"{path}:{n}: cantools cannot parse the candump line {line.strip()!r}")
            frames.append(Frame(parsed.frame_id, bytes(parsed.data)))
            times_us.append(int(m.group(1)) * 1_000_000 + int(m.group(2)))
    return frames, times_us


@dataclass
class McapRun:
    frames: list[tuple[int, Frame]]  # (direction 0 rx / 1 tx, frame), in logging order
    stamps_ns: list[int]  # each frame's log stamp, ns since the epoch
    control: list[object]  # decoded ControlCycle messages by cycle
    metadata: dict[str, dict[str, str]]


def read_mcap(path: Path) -> McapRun:
    frames: list[tuple[int, int, Frame, int]] = []
    control = []
    metadata: dict[str, dict[str, str]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, msg in reader.iter_decoded_messages(
            topics=["/can/frames", "/control"], log_time_order=False
        ):
            if channel.topic == "/can/frames":
                if msg.error_frame or msg.rtr or msg.fd or msg.extended:
                    die(f"{path}: /can/frames message {message.sequence} is not a classic 11-bit data frame")
                frames.append((message.sequence, msg.direction, Frame(msg.id, bytes(msg.data)),
                               msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec))
            else:
                control.append(msg)
        for m in reader.iter_metadata():
            metadata[m.name] = dict(m.metadata)
    # The writer numbers each channel's messages in the order the daemon logged them: that is
    # the daemon's processing order (log_time of a tx frame is taken just before send()).
    frames.sort(key=lambda t: t[0])
    control.sort(key=lambda c: c.cycle)
    return McapRun([(d, fr) for _, d, fr, _ in frames], [t for *_, t in frames], control, metadata)


def find_block(haystack: list[Frame], needle: list[Frame]) -> int | None:
    """Start index of `needle` as a contiguous block of `haystack`, or None."""
    if not needle:
        return 0
    first = needle[0]
    n = len(needle)
    for i, fr in enumerate(haystack):
        if fr == first and haystack[i : i + n] == needle:
            return i
    return None


def first_difference(a: list[Frame], b: list[Frame]) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"index {i}: capture {x}, MCAP {y}"
    return f"lengths {len(a)} (capture) vs {len(b)} (MCAP)"


def check_frames(c: Checks, dump: list[Frame], run: McapRun) -> list[int] | None:
    """Returns, for every MCAP frame, its index in the capture (None when they do not match)."""
    mcap_all = [fr for _, fr in run.frames]
    c.facts["capture_frames"] = len(dump)
    c.facts["mcap_frames"] = len(mcap_all)
    if not c.ok(len(mcap_all) > 0, f"MCAP /can/frames holds {len(mcap_all)} frames"):
        return None
    # The daemon's socket does not receive its own frames, candump's does: split by sender.
    tx_mismatch = [fr for d, fr in run.frames if (d == 1) != (fr.can_id in BENCH_TX_IDS)]
    c.ok(
        not tx_mismatch,
        "MCAP directions: every tx frame is a Sync/PilotCommand/CycleConfig and every one of those is tx"
        + (f" (first offender {tx_mismatch[0]})" if tx_mismatch else ""),
    )
    start = find_block(dump, mcap_all)
    if start is not None:
        c.facts["order"] = "total"
        c.ok(
            True,
            f"capture[{start}:{start + len(mcap_all)}] equals the MCAP's {len(mcap_all)} frames "
            "one for one (id, data, total order); "
            f"{start} frames before the run and {len(dump) - start - len(mcap_all)} after it are outside the log",
        )
        return list(range(start, start + len(mcap_all)))
    # Not one block. Two sockets on an SMP kernel need not see frames of *different* senders in
    # the same order (each CPU's receive softirq delivers its frames to every socket), and the
    # daemon logs a frame it sends when send() returns, a received one when it reads it. What
    # must hold: per identifier (one sender each) the MCAP's frames are one contiguous block of
    # the capture's, in the same order, and nothing in the capture between the run's first and
    # last logged frame is missing from the MCAP.
    positions: list[int | None] = [None] * len(mcap_all)
    by_id_dump: dict[int, list[int]] = {}
    for i, fr in enumerate(dump):
        by_id_dump.setdefault(fr.can_id, []).append(i)
    by_id_mcap: dict[int, list[int]] = {}
    for j, fr in enumerate(mcap_all):
        by_id_mcap.setdefault(fr.can_id, []).append(j)
    bad_ids = []
    for can_id, js in sorted(by_id_mcap.items()):
        idx = by_id_dump.get(can_id, [])
        s = find_block([dump[i] for i in idx], [mcap_all[j] for j in js])
        if s is None:
            bad_ids.append(f"{can_id:03X} ({len(js)} in the MCAP, {len(idx)} in the capture)")
            continue
        for k, j in enumerate(js):
            positions[j] = idx[s + k]
    if not c.ok(
        not bad_ids,
        f"per identifier, the MCAP's frames are one contiguous block of the capture's, same data and order "
        f"({', '.join(f'{k:03X}: {len(v)}' for k, v in sorted(by_id_mcap.items()))})"
        + (f"; no such block for {', '.join(bad_ids)}" if bad_ids else ""),
    ):
        return None
    lo, hi = min(positions), max(positions)
    covered = set(positions)
    # Per direction: between the first and last frame the daemon logged in that direction, the
    # capture holds nothing it did not log. (Across directions the edges differ legitimately:
    # the valve's answer to the last Sync can be on the bus before the daemon's final safe
    # command and still be read after the run was closed.)
    extra = []
    for sent in (True, False):
        mine = [p for (d, _), p in zip(run.frames, positions) if (d == 1) == sent]
        if mine:
            extra += [f"{i}: {dump[i]}" for i in range(min(mine), max(mine) + 1)
                      if i not in covered and (dump[i].can_id in BENCH_TX_IDS) == sent]
    c.ok(
        not extra,
        f"capture[{lo}:{hi + 1}] (the run) holds no frame that is missing from the MCAP"
        + (f" ({len(extra)} missing, first {extra[:3]})" if extra else ""),
    )
    tx = [p for (d, _), p in zip(run.frames, positions) if d == 1]
    rx = [p for (d, _), p in zip(run.frames, positions) if d == 0]
    inv_tx = sum(1 for a, b in zip(tx, tx[1:]) if b < a)
    inv_rx = sum(1 for a, b in zip(rx, rx[1:]) if b < a)
    inv_all = sum(1 for a, b in zip(positions, positions[1:]) if b < a)
    worst = max(abs(p - (lo + k)) for k, p in enumerate(positions))
    c.facts["order"] = "per-identifier"
    c.facts["order_inversions"] = {"all": inv_all, "tx": inv_tx, "rx": inv_rx}
    c.note(
        f"order across identifiers: {inv_all} adjacent MCAP frames in the opposite capture order "
        f"({inv_tx} among sent, {inv_rx} among received frames; at most {worst} positions apart); "
        "per identifier the order is exact"
    )
    return positions  # type: ignore[return-value]


def check_times(c: Checks, dump_times_us: list[int], run: McapRun, positions: list[int], strict: bool) -> None:
    """A received frame's MCAP stamp is the kernel's receive time that candump also logs (the
    same skb timestamp on vcan), mapped through the run's clock anchor; a sent frame's is taken
    when the daemon hands it to the transport (just before send()), so the capture can only be
    later."""
    rx = [(run.stamps_ns[j] // 1000) - dump_times_us[p] for j, ((d, _), p) in enumerate(zip(run.frames, positions)) if d == 0]
    tx = [(run.stamps_ns[j] // 1000) - dump_times_us[p] for j, ((d, _), p) in enumerate(zip(run.frames, positions)) if d == 1]
    if rx:
        worst = max(rx, key=abs)
        c.facts["rx_stamp_minus_capture_us"] = {"max_abs": abs(worst), "median": sorted(rx)[len(rx) // 2]}
        c.timing(abs(worst) <= 100, f"the MCAP's receive stamps are the capture's kernel times: {len(rx)} frames, "
                 f"largest difference {worst} us (limit 100 us; both are the same skb timestamp)", strict)
    if tx:
        c.facts["tx_stamp_minus_capture_us"] = {"min": min(tx), "median": sorted(tx)[len(tx) // 2], "max": max(tx)}
        c.ok(max(tx) <= 100, f"the MCAP's send stamps are not after the frames reached the bus: {len(tx)} frames, "
             f"stamp - capture time min {min(tx)} us, median {sorted(tx)[len(tx) // 2]} us, max {max(tx)} us")


def unwrap_cycle(last_sync: int, low: int) -> int:
    """The full cycle of an 8-bit Cycle field nearest to the last Sync (can-protocol's rule)."""
    diff = (low - last_sync) & 0xFF
    if diff >= 128:
        diff -= 256
    return (last_sync + diff) & 0xFFFFFFFF


def alive_gaps(db, frames: list[Frame]) -> dict[str, int]:
    """Frames missing per message, from skipped 4-bit alive counters (the daemon's rule: the
    first frame is accepted with any counter, a gap of n counts n lost frames, mod 16)."""
    last: dict[int, int] = {}
    gaps: dict[str, int] = {}
    for fr in frames:
        try:
            msg = db.get_message_by_frame_id(fr.can_id)
        except KeyError:
            continue
        counter = int(msg.decode(fr.data, decode_choices=False, scaling=False)["AliveCounter"])
        if fr.can_id in last:
            gap = (counter - last[fr.can_id] - 1) % 16
            if gap:
                gaps[msg.name] = gaps.get(msg.name, 0) + gap
        last[fr.can_id] = counter
    return gaps


def check_decoding(c: Checks, db, dump: list[Frame], run: McapRun, foreign_id: int | None,
                   positions: list[int] | None, result: dict) -> None:
    known = {m.frame_id for m in db.messages}
    counts: dict[str, int] = {}
    errors = []
    unknown: dict[int, int] = {}
    last_sync: int | None = None
    feedback: dict[int, tuple[int, float]] = {}  # cycle -> (raw position, decoded position)
    after_next_sync = 0
    for n, fr in enumerate(dump):
        if fr.can_id not in known:
            unknown[fr.can_id] = unknown.get(fr.can_id, 0) + 1
            continue
        msg = db.get_message_by_frame_id(fr.can_id)
        try:
            sig = msg.decode(fr.data, decode_choices=False, scaling=True, allow_truncated=False, allow_excess=False)
            raw = msg.decode(fr.data, decode_choices=False, scaling=False, allow_truncated=False, allow_excess=False)
        except Exception as e:  # cantools raises several types; every one is a failure here
            errors.append(f"frame {n} {fr}: {e}")
            continue
        counts[msg.name] = counts.get(msg.name, 0) + 1
        if fr.can_id == SYNC_ID:
            last_sync = int(raw["Cycle"])
        elif fr.can_id == FEEDBACK_ID and last_sync is not None:
            # the 8-bit Cycle unwrapped against the last Sync in the capture (can-protocol's rule)
            k = unwrap_cycle(last_sync, int(raw["Cycle"]))
            after_next_sync += k != last_sync
            if k not in feedback:
                feedback[k] = (int(raw["Position"]), float(sig["Position"]))
    c.facts["decoded"] = counts
    c.ok(
        not errors,
        f"cantools decoded {sum(counts.values())} bench frames with spoolbench.dbc without error "
        f"({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))})"
        + (f"; {len(errors)} errors, first: {errors[0]}" if errors else ""),
    )
    expected_unknown = {foreign_id} if foreign_id is not None else set()
    strangers = {f"{k:03X}": v for k, v in unknown.items() if k not in expected_unknown}
    c.ok(not strangers, "no identifier outside the DBC in the capture" + (" but the flood's" if expected_unknown else "")
         + (f" (found {strangers})" if strangers else ""))
    # Frames lost on the bus during the run, seen in the capture, against the daemon's count.
    if positions is not None:
        rx_frames = [dump[p] for (d, _), p in zip(run.frames, positions) if d == 0]
        gaps = alive_gaps(db, rx_frames)
        c.facts["alive_counter_gaps_in_capture"] = gaps
        c.ok(sum(gaps.values()) == result.get("lost_frames"),
             f"frames lost by the daemon's count ({result.get('lost_frames')}) = alive-counter gaps of the "
             f"valve's frames in the capture during the run ({sum(gaps.values())}: {gaps or 'none'})")
        if gaps:
            c.note("the valve's alive counters skip on the bus itself: its frames never reached vcan0 "
                   "(see the emulator's transport counters); the bench counted them as lost")
    # Positions: every cycle that used fresh feedback must have used exactly the bus value.
    compared = stale = 0
    bad = []
    missing = []
    for cyc in run.control:
        if cyc.stale:
            stale += 1
            continue
        fb = feedback.get(cyc.cycle)
        if fb is None:
            missing.append(cyc.cycle)
            continue
        compared += 1
        raw, pos = fb
        if not (pos == cyc.position_m and round(cyc.position_m / POSITION_LSB_M) == raw):
            bad.append(f"cycle {cyc.cycle}: capture {pos!r} m (raw {raw}), /control {cyc.position_m!r} m")
    c.facts["positions_compared"] = compared
    c.facts["stale_cycles"] = stale
    c.facts["feedback_after_next_sync_in_capture"] = after_next_sync
    c.ok(
        compared > 0 and not bad and not missing,
        f"ValveFeedback.Position (cantools) equals /control position_m in all {compared} cycles with "
        f"fresh feedback ({stale} stale cycles reuse the previous value; {after_next_sync} ValveFeedback "
        "frames come after the next Sync in the capture)"
        + (f"; {len(bad)} differ, first {bad[0]}" if bad else "")
        + (f"; no ValveFeedback in the capture for {len(missing)} of them, first {missing[:5]}" if missing else ""),
    )


def run_json(cmd: list[str]) -> object:
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        die(f"{' '.join(cmd)} failed with status {p.returncode}: {p.stderr.strip()}")
    try:
        return json.loads(p.stdout)
    except json.JSONDecodeError as e:
        die(f"{' '.join(cmd)} printed no JSON ({e}): {p.stdout[:200]!r}")
    return None


def same_float(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def check_metrics(c: Checks, spoolbench: str, mcap: Path, run: McapRun, result: dict, exact_required: bool) -> None:
    full = run_json([spoolbench, "report", str(mcap), "--format", "json-full"])
    row = run_json([spoolbench, "report", str(mcap), "--format", "json"])[0]
    c.ok(full["complete"], f"spoolbench report: the MCAP is complete (summary and footer){'' if full['complete'] else ': ' + str(full['completeness'])}")
    c.ok(not full.get("differing"), "the metrics recomputed from /control equal the daemon's recorded summary"
         + (f" (differ in {full['differing']})" if full.get("differing") else ""))
    rec = full["recorded"] or {}
    # The emulator's plant step (the daemon records the emulator's config in spoolbench.plant):
    # the simulation must integrate with the same step to be comparable bit for bit.
    step = run.metadata.get("spoolbench.plant", {}).get("emulator.plant.max_step_s")
    if not c.ok(step is not None, f"the MCAP records the emulator's plant step ({step} s)"):
        return
    sim_config = mcap.parent / "sim-config.toml"
    sim_config.write_text(f"# written by check_bench.py: the emulator's plant step\nplant_step_s = {float(step)!r}\n")
    sim_cmd = [
        spoolbench, "sim", "--config", str(sim_config), "--case", str(row["case"]), "--controller", row["controller"],
        "--rate", repr(row["rate_hz"]), "--delay", repr(row["delay_periods"]),
        "--duration", repr(result["duration_s"]), "--format", "json", "--jobs", "1",
    ]
    sim = run_json(sim_cmd)
    if not c.ok(len(sim) == 1, f"spoolbench sim gave one row ({' '.join(sim_cmd[1:])}; plant_step_s = {step})"):
        return
    sim = sim[0]
    late = int(rec.get("late_frames", -1))
    missed = int(rec.get("missed_feedback", -1))
    # a cycle the core skipped after an overrun has no Sync: the emulator then integrates two
    # periods under one command, which the simulation (every cycle run) never does
    overruns = int(rec.get("overruns", -1))
    c.facts["late_frames"] = late
    c.facts["missed_feedback"] = missed
    c.facts["overruns"] = overruns
    c.facts["metrics_run"] = {k: row.get(k) for k in METRIC_FIELDS}
    c.facts["metrics_sim"] = {k: sim.get(k) for k in METRIC_FIELDS}
    differing = [k for k in METRIC_FIELDS if not same_float(row.get(k), sim.get(k))]
    both = ", ".join(f"{k} run {row.get(k)!r} sim {sim.get(k)!r}" for k in METRIC_FIELDS)
    if late == 0 and missed == 0 and overruns == 0:
        c.facts["metrics_parity"] = "exact" if not differing else "differs"
        c.ok(not differing, f"no late or missed feedback, no skipped cycle: run metrics equal the offline simulation's bit for bit ({both})"
             + (f"; differ in {differing}" if differing else ""))
        return
    c.facts["metrics_parity"] = "loose"
    c.note(f"{late} late ValveFeedback frames, {missed} cycles without feedback and {overruns} overruns "
           f"(the emulated guest missed a deadline): metrics compared loosely: {both}")
    c.timing(False, "bit-for-bit metrics need every cycle run and every feedback in time", exact_required)
    # Loose: stale cycles reuse the previous position and skipped cycles hold the command, so
    # the errors grow; how much depends only on the host's load.
    c.timing(row["stable"] == sim["stable"], f"stability agrees with the simulation (run {row['stable']}, sim {sim['stable']})",
             exact_required)


def parse_exit_status(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().split():
        if "=" in line:
            k, v = line.split("=", 1)
            out[k] = v
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path, help="a run directory written by bench-guest.sh")
    ap.add_argument("--dbc", type=Path, required=True, help="can-protocol/spoolbench.dbc")
    ap.add_argument("--spoolbench", required=True, help="the host's spoolbench CLI binary")
    ap.add_argument("--fault", action="store_true", help="the run had a foreign flood (cangen)")
    ap.add_argument("--foreign-id", type=lambda s: int(s, 16), default=0x7FF, help="the flood's identifier (hex)")
    ap.add_argument("--exact", action="store_true",
                    help="fail on timing too: every cycle run, no late/missed feedback, metrics bit for bit")
    ap.add_argument("--summary", type=Path, help="write the facts and results as JSON here")
    args = ap.parse_args()

    d = args.run_dir
    for name in ("run.mcap", "candump.log", "status.json", "exit-status.txt", "daemon.log"):
        if not (d / name).is_file():
            die(f"{d / name} did not come back from the VM")
    c = Checks(d.name)

    # 1. processes
    st = parse_exit_status(d / "exit-status.txt")
    c.ok(st.get("daemon") == "0" and st.get("emulator") == "0",
         f"daemon and emulator stopped cleanly on SIGTERM (exit statuses: {st})")
    status = json.loads((d / "status.json").read_text())
    result = status.get("last_result") or {}
    c.ok(result.get("name") == d.name, f"the daemon reported run {d.name!r}")
    daemon_log = (d / "daemon.log").read_text(errors="replace")
    m = re.search(r"core summary: (\{.*\})", daemon_log)
    core = json.loads(m.group(1)) if m else {}
    c.facts["core_summary"] = core
    c.ok(core.get("reason") == "Completed",
         f"spoolbench-core printed its summary (it does so only on exit status 0): reason {core.get('reason')!r}, "
         f"{core.get('cycles_run')} cycles, {core.get('overruns')} overruns, wake latency max "
         f"{(core.get('wake_latency') or {}).get('max_us')} us")
    c.ok(result.get("end_reason") == "completed" and not result.get("core_lost"),
         f"run completed, the loop kept running (end_reason {result.get('end_reason')!r}, core_lost "
         f"{result.get('core_lost')}, verdict {result.get('verdict')!r})")
    c.timing(not result.get("valve_lost"), f"the valve never went silent (valve_lost {result.get('valve_lost')})", args.exact)
    c.timing(result.get("cycles_logged") == result.get("cycles_expected") and result.get("cycles_expected", 0) > 0,
             f"every cycle ran: {result.get('cycles_logged')} of {result.get('cycles_expected')} logged "
             f"({core.get('skipped_cycles')} skipped after {core.get('overruns')} overruns)", args.exact)
    c.ok(result.get("rejected_frames") == 0 and result.get("log_records_dropped") == 0,
         f"no rejected frames ({result.get('rejected_frames')}), no log records dropped ({result.get('log_records_dropped')})")
    result["duration_s"] = result.get("cycles_expected", 0) / result["summary"]["rate_hz"] if result.get("summary") else 0
    for k in ("late_feedback", "missed_feedback", "overruns", "safe_commands", "foreign_frames", "verdict"):
        c.facts[k] = result.get(k)

    dump, dump_times_us = read_candump(d / "candump.log")
    run = read_mcap(d / "run.mcap")
    db = cantools.database.load_file(str(args.dbc), strict=True)

    # 2. frames, 3. decoding, 4. metrics
    positions = check_frames(c, dump, run)
    if positions is not None:
        check_times(c, dump_times_us, run, positions, args.exact)
    check_decoding(c, db, dump, run, args.foreign_id if args.fault else None, positions, result)
    check_metrics(c, args.spoolbench, d / "run.mcap", run, result, args.exact)

    # 5. foreign traffic
    mcap_foreign = sum(1 for dr, fr in run.frames if dr == 0 and fr.can_id == args.foreign_id)
    dump_foreign = sum(1 for fr in dump if fr.can_id == args.foreign_id)
    c.facts["foreign_in_mcap"] = mcap_foreign
    c.facts["foreign_in_capture"] = dump_foreign
    if args.fault:
        emu = json.loads((d / "emulator-stats.json").read_text()) if (d / "emulator-stats.json").is_file() else {}
        c.facts["emulator_foreign"] = emu.get("foreign_frames")
        c.ok(mcap_foreign > 0 and result.get("foreign_frames") == mcap_foreign,
             f"foreign frames ignored and counted by the daemon: {result.get('foreign_frames')} counted = "
             f"{mcap_foreign} id {args.foreign_id:03X} frames in /can/frames")
        # cangen starts after the emulator and stops before it, candump runs around both: the
        # emulator saw every flood frame of the capture
        c.ok(emu.get("foreign_frames") == dump_foreign,
             f"foreign frames ignored and counted by the emulator: {emu.get('foreign_frames')} counted = "
             f"{dump_foreign} id {args.foreign_id:03X} frames in the whole capture")
    else:
        c.ok(mcap_foreign == 0 and result.get("foreign_frames") == 0,
             f"no foreign frames in a run without flood ({result.get('foreign_frames')} counted)")

    if args.summary:
        args.summary.write_text(json.dumps({"run": d.name, "passed": c.passed, "failed": c.failed,
                                            "notes": c.notes, "facts": c.facts}, indent=2, default=str) + "\n")
    print(f"[{c.label}] {len(c.passed)} passed, {len(c.failed)} failed", flush=True)
    return 1 if c.failed else 0


if __name__ == "__main__":
    sys.exit(main())
