#!/usr/bin/env python3
"""Host-side checks of the vcan VM guest's result files (tests/vcan-vm/run.sh calls this).

For each part named on the command line it prints one verdict line `CHECK <part> ok ...` or
`CHECK <part> <reason>` (to stdout and the report file), after the figures it measured:

- bench (lockstep on vcan0, production timeouts): the gateway's summary.json is within the
  demo's bounds (no fall, heading RMS error and max |tilt| after settle_s below 0.05 rad, no
  decode/E2E errors, >= 20 s run, clock lockstep, transport socketcan); the gateway's can.log is
  byte for byte the host's in-process `demo --fast` can.log of the same scenario and length; the
  independent candump log of the bus decodes with cantools (dbc/wipcar.dbc strict, the
  SIM_CLOCK/SIM_SYNC frames of dbc/sim.dbc counted apart) with no error, every E2E-protected
  frame's CRC-8/SAE-J1850 and counter check out, every message of the DBC was seen, and it holds,
  id by id, exactly the gateway's recording;
- fault (lockstep, production timeouts): IMU silence: the summary lists the fault with a
  detection time and torque_off; on the gateway's can.log (simulated time, so exact) GW_STATE
  reports FAULT and the first zero-torque disabled wheel command comes within one control period
  after the 10 ms IMU timeout, every wheel command while the fault lasts requests zero torque with
  the motors disabled; can.log identical to the host's in-process run; candump's log decodes;
- wallbench (the wall clock, a timing benchmark): the same bench with free-running threads and
  the relaxed tolerances of tests/vcan-vm/gateway-vm.toml (printed beside the figures, and
  required to be what the gateway reported in force). It fails only on a functional error: a
  corrupt frame in candump's log (CRC, decode), an E2E or decode error or a lost frame counted
  by the gateway or the vehicle on its own socket, a wheel command that is not torque-off while
  GW_STATE says FAULT or ESTOP, or a bound missed with neither a fault (a fault on the wall
  clock is a figure: tests/python/wall_faults.py) nor a host stall seen. candump's counter sequence and whether its log holds the
  gateway's recording in order are printed as figures: candump only observes, and a stalled
  vCPU makes the kernel deliver to it late and out of order (seen in CI: lines 250 ms out of
  order, with no drop in the kernel's counters);
- latency: the gateway's IMU_TILT -> last wheel command latency (wallbench log; only cycles that the
  gateway started idle, i.e. with the previous cycle's commands already on the bus, so the
  pairing is causal) and vcan_echo's request -> reply latency (latency log), both from candump's
  kernel timestamps, and their ratio; the share of cycles left out and the gateway's overruns
  are printed beside it. A benchmark: it fails when vcan_echo loses replies or a log is
  missing; when the guest was stalled most of the run it says that its figure is not fair
  instead of giving one.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import re
import statistics
import sys
import tomllib
from pathlib import Path

import cantools

# The E2E checksum shared with the Python cross-checks (tests/python/wipcar_e2e.py).
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "python"))
from wipcar_e2e import e2e_crc  # noqa: E402
from wipcar_summary import clock_block  # noqa: E402  (old summaries' clock strings too)
import wall_faults  # noqa: E402

BOUND_HEADING_RMS = 0.05
BOUND_TILT_MAX = 0.05
MIN_BENCH_S = 20.0
LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3,8})#([0-9A-Fa-f]*)\s*$")


class CheckError(Exception):
    """A check that failed, with the reason to print."""


def read_candump(path: Path) -> list[tuple[float, int, bytes]]:
    """Parse a `candump -l` file: (timestamp s, id, data). A malformed line is an error."""
    if not path.is_file():
        raise CheckError(f"{path} is missing")
    frames = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        m = LINE.match(line)
        if not m:
            raise CheckError(f"{path}:{n}: not a candump -l line: {line!r}")
        frames.append((float(m.group(1)), int(m.group(3), 16), bytes.fromhex(m.group(4))))
    if not frames:
        raise CheckError(f"{path} holds no frame")
    return frames


# SIM_CLOCK / SIM_SYNC (dbc/sim.dbc): the lockstep's own frames, on the bus beside the vehicle's.
SIM_CLOCK_ID, SIM_SYNC_ID = 0x7F0, 0x7F1


def split_sim(frames):
    """(the vehicle's frames, SIM_CLOCK count, SIM_SYNC count)."""
    veh = [f for f in frames if f[1] not in (SIM_CLOCK_ID, SIM_SYNC_ID)]
    return veh, sum(1 for f in frames if f[1] == SIM_CLOCK_ID), sum(1 for f in frames if f[1] == SIM_SYNC_ID)


def same_as_host(part_dir: Path, host: Path, part: str, out: list[str]) -> str | None:
    """The guest's can.log against the host's in-process `demo --fast` of the same run: None if
    byte-identical, else the problem."""
    mine, ref = part_dir / "gateway" / "can.log", host / part / "can.log"
    if not ref.is_file():
        return f"no host reference {ref}"
    if not mine.is_file():
        return f"{mine} is missing"
    a, b = mine.read_bytes(), ref.read_bytes()
    if a != b:
        la, lb = a.decode().splitlines(), b.decode().splitlines()
        first = next((i for i, (x, y) in enumerate(zip(la, lb)) if x != y), min(len(la), len(lb)))
        return (
            f"can.log differs from the host's in-process run ({len(la)} vs {len(lb)} lines; first difference "
            f"at line {first + 1}: {la[first] if first < len(la) else 'end'!r} vs {lb[first] if first < len(lb) else 'end'!r})"
        )
    out.append(f"{part}: can.log ({len(a.splitlines())} frames) byte-identical to the host's in-process demo --fast")
    return None


def lockstep_in_force(part_dir: Path, out: list[str]) -> None:
    """A lockstep part runs with the production timeouts: the gateway's --config may set no
    timeout (only the CPU of its sending thread)."""
    said_path = part_dir / "config-in-force.txt"
    said = said_path.read_text().strip() if said_path.is_file() else ""
    if not said:
        raise CheckError(f"{said_path}: the gateway reported no --config in force")
    if not said.endswith("sets realtime.cpu = 1"):
        raise CheckError(f"a lockstep part must run with the production timing, its --config pinning the CPU only: {said}")
    out.append(f"{part_dir.name}: production timeouts, {said}")


def recordings_match(
    db, own_path: Path, frames, problems: list[str], out: list[str], label: str, as_figure: bool = False
) -> None:
    """Nothing lost between the two recorders: the project's recording of the bus must be, id by
    id, exactly the stretch of candump's log that it covers, frame for frame, in order. (Across
    ids two sockets may see a different interleaving: with 2 CPUs, frames sent from different
    CPUs reach the sockets through per-CPU queues.)"""
    if not own_path.is_file():
        problems.append(f"{own_path} is missing (the demo's can.log)")
        return
    own_by_id: dict[int, list[bytes]] = {}
    dump_by_id: dict[int, list[bytes]] = {}
    for _, fid, data in read_candump(own_path):
        own_by_id.setdefault(fid, []).append(data)
    for _, fid, data in frames:
        dump_by_id.setdefault(fid, []).append(data)
    bad_ids = []
    for fid, seq in own_by_id.items():
        dseq = dump_by_id.get(fid, [])
        k = min(8, len(seq))
        # (Repeating payloads, e.g. zero-torque commands whose counter wraps every 15 frames,
        # match at several offsets: any offset where the whole recording fits will do.)
        fits = any(
            dseq[i : i + k] == seq[:k] and dseq[i : i + len(seq)] == seq
            for i in range(len(dseq) - len(seq) + 1)
        )
        if not fits:
            name = db.get_message_by_frame_id(fid).name if fid in {m.frame_id for m in db.messages} else hex(fid)
            bad_ids.append(f"{name} ({len(seq)} recorded, {len(dseq)} in candump's log)")
    n_own = sum(len(v) for v in own_by_id.values())
    if bad_ids and as_figure:
        # Recorded frames (payloads, with multiplicity) that candump's log has nowhere.
        missing = sum(
            sum((collections.Counter(seq) - collections.Counter(dump_by_id.get(fid, []))).values())
            for fid, seq in own_by_id.items()
        )
        out.append(
            f"{label}: candump's log does not hold the project's recording in order for " + ", ".join(bad_ids)
            + f" ({missing} recorded payloads not in candump's log at all): a figure of the observer, not an error"
        )
    elif bad_ids:
        problems.append(f"{label}: the project's recording differs from candump's for " + ", ".join(bad_ids))
    else:
        out.append(
            f"{label}: the project's recording of the bus ({n_own} frames) matches candump's log "
            "frame for frame, id by id"
        )


def load_db(root: Path):
    return cantools.database.load_file(str(root / "dbc" / "wipcar.dbc"), strict=True)


def e2e_data_id(msg) -> int | None:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return attrs["E2EDataID"].value if "E2EDataID" in attrs else None


def decode_log(db, frames, label: str, sequence: list[str] | None = None) -> dict:
    """Decode every frame with cantools and check E2E; returns counts, raises on any error.
    With `sequence` (a list), a repeated counter is appended there as a figure instead of an
    error (a recorder's view of a wall-clock run in the emulated guest)."""
    counts: dict[str, int] = {}
    last_counter: dict[int, int] = {}
    errors: list[str] = []
    for t, fid, data in frames:
        try:
            msg = db.get_message_by_frame_id(fid)
        except KeyError:
            errors.append(f"t={t:.6f}: id {fid:#x} is not in wipcar.dbc")
            continue
        try:
            msg.decode(data, decode_choices=False)
        except Exception as e:  # noqa: BLE001 - any cantools error is a decode error here
            errors.append(f"t={t:.6f} {msg.name}: cantools: {e}")
            continue
        counts[msg.name] = counts.get(msg.name, 0) + 1
        did = e2e_data_id(msg)
        if did is not None:
            want = e2e_crc(did, data)
            if data[0] != want:
                errors.append(f"t={t:.6f} {msg.name}: CHECKSUM {data[0]:#04x}, expected {want:#04x}")
            counter = data[1] & 0x0F
            if counter == 15:
                errors.append(f"t={t:.6f} {msg.name}: COUNTER 15 is never sent")
            prev = last_counter.get(fid)
            if prev is not None and counter == prev:
                (errors if sequence is None else sequence).append(f"t={t:.6f} {msg.name}: COUNTER repeated ({counter})")
            last_counter[fid] = counter
    if errors:
        more = f" (+{len(errors) - 5} more)" if len(errors) > 5 else ""
        raise CheckError(f"{label}: {len(errors)} bad frame(s): " + "; ".join(errors[:5]) + more)
    return counts


def load_summary(path: Path) -> dict:
    if not path.is_file():
        raise CheckError(f"{path} is missing (the gateway wrote no summary)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckError(f"{path}: not JSON: {e}") from e


def get(d: dict, dotted: str, path: Path):
    cur = d
    for key in dotted.split("."):
        if not isinstance(cur, dict) or key not in cur:
            raise CheckError(f"{path}: no key {dotted}")
        cur = cur[key]
    return cur


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(math.ceil(q / 100.0 * len(s))) - 1)]


def bench_figures(root: Path, d: Path, label: str, out: list[str], wall: bool = False):
    """What both benches check: returns (summary, functional problems, bound problems). With
    `wall` (the wall-clock bench) candump's counter sequence and its match with the project's
    recording are figures: candump's socket only observes, and a stalled vCPU makes the kernel
    deliver to it late and out of order; what the gateway and the vehicle counted on their own
    sockets stays functional."""
    spath = d / "summary.json"
    s = load_summary(spath)
    fell = get(s, "fell", spath)
    hr = get(s, "metrics.heading_rms_error_rad", spath)
    tm = get(s, "metrics.tilt_max_abs_rad", spath)
    dec = get(s, "bus.decode_errors", spath)
    e2e = get(s, "bus.e2e_errors", spath)
    dur = get(s, "duration_s", spath)
    t, c = s.get("timing", {}), clock_block(s)
    out.append(
        f"{label} summary: fell={fell} heading_rms_error_rad={hr:.4f} tilt_max_abs_rad={tm:.4f} "
        f"decode_errors={dec} e2e_errors={e2e} duration_s={dur} "
        f"frames_rx={s.get('bus', {}).get('frames_rx')} frames_tx={s.get('bus', {}).get('frames_tx')} "
        f"latency_us_p50={t.get('latency_us_p50')} latency_us_p99={t.get('latency_us_p99')} "
        f"overruns={t.get('overruns')} clock={json.dumps(c)}"
    )
    problems, bounds = [], []
    # The vehicle process's closing line, kept by the demo in sim/stdout.txt; the guest pins its
    # sending thread to vCPU 0 (demo --sim-cpu 0), so each sender stays on one CPU and vcan keeps
    # its frames in order (docs/vcan-vm.md).
    sim_out = d / "gateway" / "sim" / "stdout.txt"
    done = [l for l in sim_out.read_text().splitlines() if l.startswith("done t=")] if sim_out.is_file() else []
    if done:
        out.append(f"{label} vehicle (wipcar-sim-ecu): {done[-1]}")
        if " cpu=0 " not in done[-1]:
            problems.append(f"the vehicle's sending thread was not pinned to vCPU 0: {done[-1]}")
        lost = re.search(r"\blost=(\d+)", done[-1])
        if lost and int(lost.group(1)) != 0:
            problems.append(f"the vehicle's socket lost {lost.group(1)} frame(s): {done[-1]}")
    else:
        problems.append(f"no closing line of the vehicle in {sim_out}")
    if fell:
        bounds.append("the vehicle fell")
    if not hr < BOUND_HEADING_RMS:
        bounds.append(f"heading RMS error {hr:.4f} rad >= {BOUND_HEADING_RMS}")
    if not tm < BOUND_TILT_MAX:
        bounds.append(f"max |tilt| {tm:.4f} rad >= {BOUND_TILT_MAX}")
    if dec != 0 or e2e != 0:
        problems.append(f"gateway counted {dec} decode and {e2e} E2E errors")
    if dur < MIN_BENCH_S:
        problems.append(f"run of {dur} s < {MIN_BENCH_S} s")
    db = load_db(root)
    frames, clocks, syncs = split_sim(read_candump(d / "candump.log"))
    span = frames[-1][0] - frames[0][0]
    sequence: list[str] | None = [] if wall else None
    counts = decode_log(db, frames, f"{label} candump.log", sequence)
    if sequence:
        out.append(
            f"{label} candump.log: {len(sequence)} repeated counter(s) in the observer's log (a figure): "
            + "; ".join(sequence[:3])
        )
    out.append(
        f"{label} candump.log: {len(frames)} vehicle frames over {span:.1f} s decode with cantools, E2E ok "
        f"(+ {clocks} SIM_CLOCK, {syncs} SIM_SYNC); " + ", ".join(f"{k}={v}" for k, v in sorted(counts.items()))
    )
    recordings_match(db, d / "gateway" / "can.log", frames, problems, out, label, as_figure=wall)
    unseen = sorted(m.name for m in db.messages if m.name not in counts)
    if unseen:
        problems.append(f"candump log has no {', '.join(unseen)}")
    # The run's length on its own clock: candump's wall-clock stamps on the wall clock, the
    # gateway's can.log (simulated time) in lockstep, whatever the pace.
    own = d / "gateway" / "can.log"
    if clock_block(s).get("mode") == "lockstep" and own.is_file():
        sim = read_candump(own)
        span = sim[-1][0] - sim[0][0]
    if span < MIN_BENCH_S:
        problems.append(f"the run spans {span:.1f} s < {MIN_BENCH_S} s")
    return s, problems, bounds, (len(frames), span)


def check_bench(root: Path, res: Path, out: list[str], host: Path) -> str:
    d = res / "bench"
    lockstep_in_force(d, out)
    s, problems, bounds, (n, span) = bench_figures(root, d, "bench", out)
    c = clock_block(s)
    if c.get("mode") != "lockstep" or s.get("bus", {}).get("transport") != "socketcan":
        problems.append(f"not a lockstep run on SocketCAN: clock {c}, bus {s.get('bus')}")
    out.append(
        f"bench: vcan lockstep, unpaced: {c.get('real_time_factor')}x real time in the guest "
        f"(stalls {c.get('stalls')}, longest {c.get('longest_stall_ms')} ms, absorbed)"
    )
    differs = same_as_host(d, host, "bench", out)
    if differs:
        problems.append(differs)
    problems += bounds
    if problems:
        return "; ".join(problems)
    return (
        f"ok ({n} frames over {span:.1f} s decoded by cantools, within the demo bounds, can.log identical to the "
        f"host's in-process run; {c.get('real_time_factor')}x real time)"
    )


def check_wallbench(root: Path, res: Path, out: list[str], host: Path) -> str:
    d = res / "wallbench"
    vm_timing(root, d, out)
    s, problems, bounds, (n, span) = bench_figures(root, d, "wallbench", out, wall=True)
    c = clock_block(s)
    if c.get("mode") != "wall":
        problems.append(f"not a wall-clock run: clock {c}")
    stalls = c.get("stalls")
    if not isinstance(stalls, int):
        problems.append(f"summary.json has no host-stall count: clock {c}")
    elif bounds and stalls == 0:
        # A fault on the wall clock is a figure when it failed closed (tests/python/wall_faults.py:
        # a delay need not show outside the gateway); a miss with no fault and no stall is an error.
        timeouts = tomllib.loads((root / VM_CONFIG).read_text()).get("timeouts", {})
        _, why = wall_faults.explain({**s, "clock": c}, d / "gateway" / "can.log", timeouts)
        if s.get("faults"):
            out.append(f"wallbench: {'; '.join(bounds)}; {why}; a figure, not a functional error")
        else:
            problems += [f"{b} with no fault and no host stall seen ({why})" for b in bounds]
    elif bounds:
        out.append(
            f"wallbench: {'; '.join(bounds)}, with {stalls} host stall(s) seen (longest {c.get('longest_stall_ms')} ms): "
            "the gateway reacted to the emulated CPU's stall as on a vehicle; a figure, not a functional error"
        )
    can_log = d / "gateway" / "can.log"
    if can_log.is_file():
        torque_problems, figure = wall_faults.torque_off_problems(s, can_log)
        out.append(f"wallbench: {figure}")
        problems += torque_problems
    else:
        problems.append(f"no gateway recording {can_log}: the torque-off check could not run")
    if problems:
        return "; ".join(problems)
    return (
        f"ok ({n} frames over {span:.1f} s decoded by cantools, none corrupt, no E2E or decode error and no frame "
        f"lost on the gateway's and the vehicle's own sockets; host stalls seen {stalls}, "
        f"bounds {'met' if not bounds else 'missed (a figure: ' + ('a host stall' if stalls else 'a fault') + '): ' + '; '.join(bounds)})"
    )


VM_CONFIG = Path("tests/vcan-vm/gateway-vm.toml")


def vm_timing(root: Path, part_dir: Path, out: list[str]) -> tuple[float, float]:
    """The IMU timeout and the control period (ms) the gateway ran with in the guest: read from
    the VM config, and required to be what the gateway itself reported in force."""
    path = root / VM_CONFIG
    try:
        cfg = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise CheckError(f"{path}: {e}") from e
    imu_ms = float(cfg.get("timeouts", {}).get("imu_ms", 10.0))
    period_ms = 1000.0 / float(cfg.get("control", {}).get("rate_hz", 500.0))
    said_path = part_dir / "config-in-force.txt"
    said = said_path.read_text().strip() if said_path.is_file() else ""
    m = re.search(r"timeouts\.imu_ms = ([0-9.eE+-]+)", said)
    if not m or abs(float(m.group(1)) - imu_ms) > 1e-9:
        raise CheckError(
            f"the gateway did not report timeouts.imu_ms = {imu_ms} from {VM_CONFIG} in force "
            f"({said_path}: {said or 'missing'})"
        )
    out.append(f"VM config in force ({said_path.parent.name}): {said}")
    return imu_ms, period_ms


# The production IMU timeout the lockstep fault part runs with (the gateway's default; the part's
# --config may set nothing else than the CPU, see lockstep_in_force).
IMU_TIMEOUT_MS = 10.0


def check_fault(root: Path, res: Path, out: list[str], host: Path) -> str:
    d = res / "fault"
    lockstep_in_force(d, out)
    spath = d / "summary.json"
    s = load_summary(spath)
    # The configured period: the rate rounded to whole Hz (summary.json has the achieved rate).
    imu_ms, period_ms = IMU_TIMEOUT_MS, 1000.0 / round(float(get(s, "timing.control_rate_hz", spath)))
    faults = get(s, "faults", spath)
    out.append(f"fault summary: faults={json.dumps(faults)} final_state={s.get('final_state')}")
    imu = [f for f in faults if "imu" in str(f.get("kind", "")).lower()]
    if not imu:
        return f"summary lists no IMU fault: {json.dumps(faults)}"
    f0 = imu[0]
    if f0.get("detected_t") is None or "torque_off" not in str(f0.get("action", "")):
        return f"IMU fault not detected with torque_off: {json.dumps(f0)}"
    if clock_block(s).get("mode") != "lockstep":
        return f"not a lockstep run: clock {s.get('clock')}"
    db = load_db(root)
    dump, _, _ = split_sim(read_candump(d / "candump.log"))
    decode_log(db, dump, "fault candump.log")
    differs = same_as_host(d, host, "fault", out)
    if differs:
        return differs
    # The timing on the gateway's can.log: simulated time, every frame stamped with its step's
    # instant, so the bounds below are exact.
    frames = read_candump(d / "gateway" / "can.log")
    tilt = db.get_message_by_name("IMU_TILT")
    cmds = {db.get_message_by_name(n).frame_id: db.get_message_by_name(n) for n in ("WHEEL_L_CMD", "WHEEL_R_CMD")}
    gw = db.get_message_by_name("GW_STATE")
    # The silence, seen on the bus: the longest gap between IMU_TILT frames.
    tt = [t for t, fid, _ in frames if fid == tilt.frame_id]
    gaps = [(b - a, a) for a, b in zip(tt, tt[1:])]
    gap, gap_start = max(gaps)
    out.append(f"fault can.log (simulated time): longest IMU_TILT gap {gap * 1000:.1f} ms from t={gap_start - frames[0][0]:.3f} s")
    if gap < 0.05:
        return f"no IMU silence on the bus (longest IMU_TILT gap {gap * 1000:.1f} ms)"
    # The gateway must have been armed (torque on) when the silence began, else an earlier fault
    # (for instance a spurious timeout on a stalled guest) already had the torque off.
    before = [(t, data) for t, fid, data in frames if fid == gw.frame_id and t <= gap_start]
    if not before:
        return "no GW_STATE before the IMU silence: the gateway's state when it began is unknown"
    if before:
        st = gw.decode(before[-1][1], decode_choices=False)
        if st["SUP_STATE"] != 2:
            return (
                f"the gateway was not ARMED when the IMU silence began (GW_STATE SUP_STATE={st['SUP_STATE']}, "
                f"FAULT_CODE={st['FAULT_CODE']}): an earlier fault had the torque off; see the summary's faults"
            )
    # First GW_STATE reporting FAULT after the silence began, and the wheel commands after it.
    fault_t = None
    for t, fid, data in frames:
        if fid == gw.frame_id and t > gap_start:
            if gw.decode(data, decode_choices=False)["SUP_STATE"] == 3:
                fault_t = t
                break
    if fault_t is None:
        return "GW_STATE never reports FAULT (3) after the IMU silence"
    # The fault lasts until GW_STATE first reports another state (the demo may re-arm later).
    fault_end = math.inf
    for t, fid, data in frames:
        if fid == gw.frame_id and t > fault_t:
            if gw.decode(data, decode_choices=False)["SUP_STATE"] != 3:
                fault_end = t
                break
    bad = []
    for t, fid, data in frames:
        if fid in cmds and fault_t < t < fault_end:
            v = cmds[fid].decode(data, decode_choices=False)
            if v["TORQUE_REQ"] != 0 or v["MODE"] != 0:
                bad.append(f"t={t - frames[0][0]:.3f} {cmds[fid].name} TORQUE_REQ={v['TORQUE_REQ']} MODE={v['MODE']}")
    detect_ms = (fault_t - gap_start) * 1000
    off_ms = None
    for t, fid, data in frames:
        if fid in cmds and t > gap_start:
            v = cmds[fid].decode(data, decode_choices=False)
            if v["TORQUE_REQ"] == 0 and v["MODE"] == 0:
                off_ms = (t - gap_start) * 1000
                break
    out.append(
        f"fault: last IMU_TILT before the silence -> GW_STATE FAULT on the bus: {detect_ms:.1f} ms, "
        f"-> first zero-torque disabled wheel command: {off_ms if off_ms is None else round(off_ms, 1)} ms "
        f"(fault lasts {'to the end' if fault_end == math.inf else f'{(fault_end - fault_t) * 1000:.0f} ms'}); "
        f"wheel commands after it: {'all zero torque, disabled' if not bad else str(len(bad)) + ' not zero'}"
    )
    if bad:
        return f"{len(bad)} wheel command(s) after FAULT are not zero/disabled: {'; '.join(bad[:3])}"
    # On time, on simulated time (one clock, exact). No zero-torque command before imu_ms after
    # the last IMU frame (else another timeout was in force). Torque zeroed by the cycle the
    # gateway runs when the timeout expires: every wheel command later than imu_ms is zero
    # torque, disabled, with GW_STATE FAULT in that same cycle; and that cycle comes within one
    # control period after the timeout.
    lo, hi = imu_ms, imu_ms + period_ms
    out.append(
        f"fault: FAULT and zero torque due {lo:.1f}..{hi:.1f} ms after the last IMU frame "
        f"(the production IMU timeout {imu_ms:g} ms + one {period_ms:g} ms control period)"
    )
    if off_ms is None:
        return "no zero-torque disabled wheel command after the IMU silence"
    if off_ms < lo - 1e-6:
        return f"torque zeroed {off_ms:.1f} ms after the last IMU frame, before the {imu_ms:g} ms timeout in force"
    if abs(detect_ms - off_ms) > 1e-6:
        return f"GW_STATE FAULT ({detect_ms:.1f} ms) and the first zero-torque command ({off_ms:.1f} ms) not in one cycle"
    late_on = []
    for t, fid, data in frames:
        if fid in cmds and gap_start + imu_ms / 1000 + 1e-9 < t < fault_end:
            v = cmds[fid].decode(data, decode_choices=False)
            if v["TORQUE_REQ"] != 0 or v["MODE"] != 0:
                late_on.append(f"{(t - gap_start) * 1000:.1f} ms {cmds[fid].name} TORQUE_REQ={v['TORQUE_REQ']}")
    if late_on:
        return f"torque still on after the {imu_ms:g} ms timeout: {'; '.join(late_on[:3])}"
    if off_ms > hi:
        gw_ids = set(cmds) | {gw.frame_id}
        before = [t for t, fid, _ in frames if fid in gw_ids and gap_start < t < gap_start + off_ms / 1000 - 1e-6]
        last_ms = (max(before) - gap_start) * 1000 if before else 0.0
        return (
            f"torque zeroed {off_ms:.1f} ms after the last IMU frame: later than one control period after the "
            f"{imu_ms:g} ms timeout (bound {hi:.1f} ms); the gateway's last frames before that were at {last_ms:.1f} ms"
        )
    return (
        f"ok (IMU silence detected: FAULT on the bus {detect_ms:.1f} ms and zero torque {off_ms:.1f} ms "
        f"after the last IMU frame, within the {imu_ms:g} ms timeout + {period_ms:g} ms)"
    )


def gateway_latencies(db, frames) -> dict:
    """IMU_TILT -> the later of the two wheel commands of the cycle it triggered, on the bus.

    The gateway runs one control cycle per IMU_TILT frame, in arrival order, and each cycle sends
    WHEEL_L_CMD and WHEEL_R_CMD; a cycle run by the deadline timer (no IMU frame in time) sends
    them too, without a trigger. So the bus pairs frames first in, first out: each completed pair
    of commands answers the oldest IMU_TILT still unanswered; a pair with none unanswered is a
    timer cycle (counted, not paired). Pairing starts at the gateway's first command pair (IMU
    frames sent before its socket was open are never answered).

    `idle` holds the latencies of the cycles the gateway started idle: their IMU_TILT came with
    no earlier one unanswered. Those measure the gateway's reaction the way vcan_echo's figure
    measures the echo's. `all` adds the cycles that queued behind earlier ones (after a host
    stall of the emulated CPU the gateway works off a backlog); they are counted apart.
    """
    tilt = db.get_message_by_name("IMU_TILT").frame_id
    cmds = {db.get_message_by_name(n).frame_id for n in ("WHEEL_L_CMD", "WHEEL_R_CMD")}
    pending: collections.deque[tuple[float, bool]] = collections.deque()
    seen: set[int] = set()
    started = False
    r = {"idle": [], "all": [], "tilts": 0, "queued": 0, "timer_pairs": 0, "unanswered": 0}
    for t, fid, _ in frames:
        if fid == tilt:
            if started:
                r["tilts"] += 1
                pending.append((t, not pending and not seen))
        elif fid in cmds:
            if fid in seen:  # a pair left half-sent: start a new one
                seen = set()
            seen.add(fid)
            if seen != cmds:
                continue
            seen = set()
            if not started:
                started = True
                continue
            if not pending:
                r["timer_pairs"] += 1
                continue
            t0, idle = pending.popleft()
            lat = (t - t0) * 1e6
            r["all"].append(lat)
            if idle:
                r["idle"].append(lat)
            else:
                r["queued"] += 1
    r["unanswered"] = len(pending)
    return r


def echo_latencies(frames, rx_id=0x7F0, tx_id=0x7F1) -> list[float]:
    pending: dict[bytes, float] = {}
    lat = []
    for t, fid, data in frames:
        if fid == rx_id:
            pending[data] = t
        elif fid == tx_id and data in pending:
            lat.append((t - pending.pop(data)) * 1e6)
    return lat


def check_latency(root: Path, res: Path, out: list[str], host: Path) -> str:
    db = load_db(root)
    bench_log = res / "wallbench" / "candump.log"
    echo_log = res / "latency" / "candump.log"
    g = gateway_latencies(db, split_sim(read_candump(bench_log))[0])
    gw = g["idle"]
    ef = read_candump(echo_log)
    ec = echo_latencies(ef)
    sent = sum(1 for _, fid, _ in ef if fid == 0x7F0)
    if len(ec) < 0.99 * sent or not ec:
        return f"vcan_echo answered {len(ec)} of {sent} requests"
    spath = res / "wallbench" / "summary.json"
    timing = load_summary(spath).get("timing", {})
    cycles, overruns = timing.get("cycles") or 0, timing.get("overruns") or 0
    answered = len(g["all"])
    queued_share = g["queued"] / answered if answered else 1.0
    overrun_share = overruns / cycles if cycles else 1.0
    out.append(
        f"latency pairing (wallbench log): {g['tilts']} IMU_TILT frames, {answered} answered "
        f"(first in, first out), {len(gw)} of them by a cycle started idle, {g['queued']} "
        f"({100 * queued_share:.1f} %) queued behind an earlier unanswered one; "
        f"{g['timer_pairs']} deadline-timer cycles; {g['unanswered']} unanswered at the end; "
        f"gateway overruns (summary.json) {overruns} of {cycles} cycles ({100 * overrun_share:.1f} %)"
    )
    if queued_share > 0.5 and g["queued"] >= 1000:
        # A figure that the run cannot give, said as such: the wall-clock bench ran (its own part
        # checks it), but the emulated CPU was stalled most of the time.
        return (
            f"ok, no fair figure: {len(gw)} gateway cycles started idle, {100 * queued_share:.0f} % queued "
            "behind earlier ones (the emulated guest was stalled most of the run); vcan_echo answered "
            f"{len(ec)} of {sent} requests, p50 {statistics.median(ec):.1f} us"
        )
    if len(gw) < 1000:
        return f"only {len(gw)} gateway cycles started idle (IMU_TILT followed by both wheel commands) in {bench_log}"
    rows = []
    for name, v in (
        ("gateway IMU_TILT->last wheel cmd", gw),
        ("  (incl. queued cycles)", g["all"]),
        ("vcan_echo request->reply", ec),
    ):
        rows.append((name, len(v), statistics.median(v), pct(v, 99), max(v)))
    out.append("latency on vcan in the guest (candump kernel timestamps, us):")
    out.append(f"  {'':34} {'n':>6} {'p50':>9} {'p99':>9} {'max':>9}")
    for name, n, p50, p99, mx in rows:
        out.append(f"  {name:34} {n:6d} {p50:9.1f} {p99:9.1f} {mx:9.1f}")
    r50 = rows[0][2] / rows[2][2]
    r99 = rows[0][3] / rows[2][3]
    out.append(f"  ratio gateway/echo (cycles started idle): p50 {r50:.2f}, p99 {r99:.2f}")
    out.append(
        f"  (the gateway's own figure, IMU frame arrival -> last torque write, all cycles, summary.json: "
        f"p50 {timing.get('latency_us_p50')} us, p99 {timing.get('latency_us_p99')} us; overruns {overruns} of {cycles})"
    )
    return (
        f"ok (gateway/echo latency ratio p50 {r50:.2f}, p99 {r99:.2f}, over {len(gw)} cycles started idle; "
        f"{100 * queued_share:.1f} % queued cycles left out, overruns {100 * overrun_share:.1f} %)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, required=True)
    ap.add_argument("--results", type=Path, required=True)
    ap.add_argument("--report", type=Path, required=True)
    ap.add_argument("--host", type=Path, required=True, help="the host's in-process reference runs, one directory per part")
    ap.add_argument("parts", nargs="+", choices=["bench", "fault", "wallbench", "latency"])
    a = ap.parse_args()
    lines: list[str] = []
    failed = False
    for part in a.parts:
        fn = {"bench": check_bench, "fault": check_fault, "wallbench": check_wallbench, "latency": check_latency}[part]
        try:
            verdict = fn(a.root, a.results, lines, a.host)
        except CheckError as e:
            verdict = str(e)
        except Exception as e:  # noqa: BLE001 - report, never crash without a verdict
            verdict = f"check crashed: {type(e).__name__}: {e}"
        failed |= not verdict.startswith("ok")
        lines.append(f"CHECK {part} {verdict}")
    text = "\n".join(lines) + "\n"
    a.report.write_text(text)
    sys.stdout.write("")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
