"""A wall-clock run's faults: what they did on the bus (checked) and what explains them (figures).

On the wall clock the production timeouts are live: when the host delays the vehicle's frames
past a timeout, the gateway must fault and take the torque off, as on a vehicle. So a fault in a
wall-clock benchmark is not by itself an error, and its cause cannot be told from the outside
with certainty: a delay the vehicle's recording does not show (the frames were sent on time,
and the transport or the gateway's reader ran late) trips the same timeout. CI runs on 229cbe1
and efd5f53 had both kinds: IMU_TILT frames 10.4 ms apart in the vehicle's recording, and 9.6 ms
apart with a 10 ms timeout that fired at the gateway, neither seen by the gateway's stall
detector (10 ms or more).

What is checked, because it must hold whatever the host does, is that a fault fails closed:
from the GW_STATE frame that announces FAULT or ESTOP until the next one that announces another
state, every wheel command on the bus is DISABLED with zero torque (`torque_off_violations`).
What explains a fault (a host stall, the largest gap of its input's frames against its timeout)
is printed beside the figures (`explain`).
"""
import collections

# The input whose frames each timeout fault watches (ids of dbc/wipcar.dbc), and the config key
# of its timeout (config/gateway.example.toml [timeouts]).
TIMEOUT_INPUTS = {
    "imu_timeout": ((0x080, 0x081), "imu_ms"),
    "wheel_left_timeout": ((0x120,), "wheel_ms"),
    "wheel_right_timeout": ((0x121,), "wheel_ms"),
    "pedals_timeout": ((0x200,), "pedals_ms"),
}
# The motors' own watchdog on the gateway's commands (sim-ecu's motor model, the production
# 20 ms): a motor fault reported by the vehicle follows a gap in WHEEL_x_CMD this long.
MOTOR_WATCHDOG_MS = 20.0
MOTOR_INPUTS = {"motor_fault_left": (0x110,), "motor_fault_right": (0x111,)}
# The faults a scenario injects ([[faults]] kind of sim-ecu's scenario files).
INJECTED = {"imu_silence", "wheel_silence", "stuck_imu", "bad_crc", "counter_jump", "frame_delay", "motor_fault"}
DEFAULT_TIMEOUTS_MS = {"imu_ms": 10.0, "wheel_ms": 10.0, "pedals_ms": 100.0}


def frames(can_log):
    """(line number, line, id, data) of every frame of a candump -l log; a line that is not one
    is a ValueError naming it."""
    with open(can_log) as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if len(parts) < 3 or "#" not in parts[2]:
                raise ValueError(f"{can_log}:{n}: not a candump -l line: {line!r}")
            fid, data = parts[2].split("#", 1)
            yield n, line, float(parts[0].strip("()")), int(fid, 16), data


def largest_gaps(can_log):
    """Largest interval between consecutive frames of each id in a candump -l log, in ms."""
    last, gaps = {}, collections.defaultdict(float)
    for _, _, t, fid, _ in frames(can_log):
        if fid in last:
            gaps[fid] = max(gaps[fid], (t - last[fid]) * 1e3)
        last[fid] = t
    return gaps


def explain(summary, can_log, timeouts_ms=None):
    """(explained, text) for a wall-clock run's summary.json and its vehicle-side can.log: a
    figure. explained is True when the run has no fault, or when its first fault (the later ones
    follow from the torque going off) is explained by a host stall or by a gap in its input's
    frames at least as long as its timeout in the vehicle's recording."""
    timeouts_ms = {**DEFAULT_TIMEOUTS_MS, **(timeouts_ms or {})}
    faults = summary["faults"]
    stalls = summary["clock"]["stalls"]
    if not faults:
        return True, "no fault"
    first = faults[0]["kind"]
    if first in INJECTED:
        return True, f"first fault {first}, injected by the scenario"
    gaps = largest_gaps(can_log)
    if first in TIMEOUT_INPUTS:
        ids, key = TIMEOUT_INPUTS[first]
        limit = timeouts_ms[key]
    elif first in MOTOR_INPUTS:
        ids, limit = MOTOR_INPUTS[first], MOTOR_WATCHDOG_MS
    else:
        ids, limit = (), None
    gap = max((gaps.get(i, 0.0) for i in ids), default=0.0)
    figures = (
        f"first fault {first}; host stalls seen {stalls}; "
        + (f"largest gap of its input {gap:.1f} ms against its {limit:g} ms timeout" if ids else "no input gap explains this kind")
    )
    if stalls > 0:
        return True, figures + ": the host stalled, and the gateway reacted as on a vehicle"
    if ids and gap >= limit:
        return True, figures + ": the host delayed the vehicle's frames past the timeout, and the gateway reacted as on a vehicle"
    return False, figures + (
        ": the vehicle sent its frames in time, so the delay was on the way or at the gateway's "
        "reader (not seen by the stall detector)"
    )


GW_STATE, WHEEL_CMDS = 0x050, (0x110, 0x111)
FAULT_STATES = {3: "FAULT", 4: "ESTOP"}  # VAL_ 80 SUP_STATE of dbc/wipcar.dbc
# The fault actions that take the torque off (summary.json faults[].action); pedals_timeout and
# gcs_link_loss ramp the speed reference to 0 and stay ARMED.
TORQUE_OFF_ACTIONS = {"torque_off", "estop"}


def torque_off_violations(can_log):
    """Wheel commands that were not torque-off while the gateway announced FAULT or ESTOP.

    Returns (violations, windows, checked): the offending can.log lines, the number of FAULT /
    ESTOP windows seen, and the wheel commands checked inside them. Raw bytes of
    dbc/wipcar.dbc: GW_STATE's SUP_STATE is the high nibble of byte 1; WHEEL_x_CMD's MODE the
    high nibble of byte 1 (0 = DISABLED), TORQUE_REQ bytes 2-3, little-endian, signed.

    A cycle sends both wheel commands, then GW_STATE when it is due (every 10 ms) or the state
    changed (control_cycle.rs). So the last command of each wheel before a GW_STATE that
    announces a new state belongs to that state: the cycle that entered FAULT must already have
    sent torque-off, and the cycle that left it (for STANDBY, or ARMED after a reset) is judged
    by the state it left for. Every other command is judged by the state last announced.
    """
    violations, windows, checked = [], 0, 0
    state = None
    pending = []  # wheel commands since the last GW_STATE: (line no., line, torque off?, id)

    def judge(cmds, fault):
        nonlocal checked
        if fault:
            checked += len(cmds)
            violations.extend(f"{can_log}:{n}: {line}" for n, line, off, _ in cmds if not off)

    for n, line, _, fid, data_s in frames(can_log):
        data = bytes.fromhex(data_s)
        if fid in WHEEL_CMDS:
            off = len(data) >= 4 and data[1] >> 4 == 0 and int.from_bytes(data[2:4], "little", signed=True) == 0
            pending.append((n, line.strip(), off, fid))
        elif fid == GW_STATE and len(data) >= 2:
            new = data[1] >> 4
            was_fault, now_fault = state in FAULT_STATES, new in FAULT_STATES
            if new != state and state is not None:
                # The transition cycle's commands: the last one of each wheel.
                last = {c[3]: i for i, c in enumerate(pending)}
                cut = min(last.values(), default=len(pending))
                judge(pending[:cut], was_fault)
                judge(pending[cut:], now_fault)
            else:
                judge(pending, was_fault)
            pending = []
            windows += now_fault and not was_fault
            state = new
    judge(pending, state in FAULT_STATES)
    return violations, windows, checked


def torque_off_problems(summary, can_log):
    """The torque-off rule on one run, for every check that judges one (stage 60's wall-clock
    bench, the VM's wallbench): no wheel command that is not torque-off while the gateway
    announced FAULT or ESTOP, and a torque-off fault in summary.json shown on the bus as such a
    window with wheel commands in it (a fault whose cut the bus never showed is not proof of one).

    Returns (problems, figure): what is wrong (empty when the rule holds) and the figure line.
    """
    violations, windows, checked = torque_off_violations(can_log)
    problems = []
    if violations:
        problems.append("torque not off while the gateway said FAULT/ESTOP: " + "; ".join(violations[:3]))
    if checked == 0 and any(f.get("action") in TORQUE_OFF_ACTIONS for f in summary.get("faults", [])):
        problems.append("a torque-off fault that the bus never showed as FAULT/ESTOP with wheel commands")
    figure = f"{windows} FAULT/ESTOP window(s) on the bus, {checked} wheel commands in them, {len(violations)} not torque-off"
    return problems, figure


def selftest():
    """Both verdicts on made-up runs: the rules can say no, and say why."""
    import pathlib
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        _selftest(pathlib.Path(tmp) / "wall_faults_selftest.log")


def _selftest(log):
    # IMU_TILT every 2 ms, then 10.4 ms apart once (the CI run of 229cbe1); wheels every 2 ms.
    ts = [i * 0.002 for i in range(50)] + [0.098 + 0.0104 + i * 0.002 for i in range(50)]
    lines = [f"({100 + t:.6f}) can0 080#{'00' * 8}" for t in ts]
    lines += [f"({100 + i * 0.002:.6f}) can0 120#{'00' * 8}" for i in range(100)]
    log.write_text("\n".join(sorted(lines)) + "\n")
    assert abs(largest_gaps(log)[0x080] - 10.4) < 1e-6, largest_gaps(log)
    quiet = {"clock": {"stalls": 0}}

    def cmds(t, mode, tq, counter=7):
        """One cycle's wheel commands, as the gateway sends them (a non-zero counter shares
        byte 1 with MODE)."""
        payload = bytes([0x5A, mode << 4 | counter]) + tq.to_bytes(2, "little", signed=True) + bytes(4)
        return [f"({t:.6f}) can0 {i:03X}#{payload.hex().upper()}" for i in WHEEL_CMDS]

    def state(t, sup, counter=9):
        return f"({t:.6f}) can0 050#A5{sup << 4 | counter:02X}000000000000"

    assert explain({**quiet, "faults": []}, log)[0]
    assert explain({**quiet, "faults": [{"kind": "imu_timeout"}]}, log)[0]
    assert not explain({**quiet, "faults": [{"kind": "wheel_left_timeout"}]}, log)[0]
    assert not explain({**quiet, "faults": [{"kind": "imu_timeout"}]}, log, {"imu_ms": 11.0})[0]
    assert not explain({**quiet, "faults": [{"kind": "overrun"}]}, log)[0]
    assert explain({"clock": {"stalls": 1}, "faults": [{"kind": "overrun"}]}, log)[0]
    assert "injected" in explain({**quiet, "faults": [{"kind": "imu_silence"}]}, log)[1]
    # Cycles in the gateway's order (commands, then GW_STATE when due or changed): armed with
    # torque; the fault cycle already torque-off; FAULT; STANDBY; a reset straight to ARMED from
    # ESTOP, whose cycle sends torque before GW_STATE says ARMED. No violation.
    good = [*cmds(0.000, 1, 100), state(0.000, 2), *cmds(0.002, 1, 10000),
            *cmds(0.004, 0, 0), state(0.004, 3), *cmds(0.006, 0, 0), *cmds(0.008, 0, 0),
            *cmds(1.000, 0, 0), state(1.000, 1), *cmds(1.002, 0, 0), state(1.010, 1),
            *cmds(1.012, 0, 0), state(1.012, 4), *cmds(1.014, 0, 0),
            *cmds(1.016, 1, -500), state(1.016, 2), *cmds(1.018, 1, -500)]
    log.write_text("\n".join(good) + "\n")
    assert torque_off_violations(log) == ([], 2, 10), torque_off_violations(log)
    # Torque one cycle late (the fault cycle still enabled), torque during ESTOP, enabled with
    # zero torque in FAULT: each a violation.
    late = [*cmds(0.000, 1, 100), state(0.000, 2), *cmds(0.002, 1, 100), state(0.002, 3), *cmds(0.004, 0, 0)]
    log.write_text("\n".join(late) + "\n")
    v, windows, checked = torque_off_violations(log)
    assert (len(v), windows, checked) == (2, 1, 4), (v, windows, checked)
    bad = [*cmds(0.0, 0, 0), state(0.0, 4), *cmds(0.002, 0, 1), *cmds(0.004, 0, 0), state(0.004, 3),
           *cmds(0.006, 1, 0), *cmds(0.008, 0, 0), state(0.008, 1), *cmds(0.010, 1, 5)]
    log.write_text("\n".join(bad) + "\n")
    v, windows, checked = torque_off_violations(log)
    assert (len(v), windows, checked) == (4, 1, 6), (v, windows, checked)
    cut = {"faults": [{"kind": "imu_timeout", "action": "torque_off"}]}
    problems, figure = torque_off_problems(cut, log)
    assert len(problems) == 1 and problems[0].startswith("torque not off"), problems
    assert figure == "1 FAULT/ESTOP window(s) on the bus, 6 wheel commands in them, 4 not torque-off", figure
    log.write_text("\n".join(good) + "\n")
    assert torque_off_problems(cut, log) == ([], "2 FAULT/ESTOP window(s) on the bus, 10 wheel commands in them, 0 not torque-off")
    # A torque-off fault the bus never showed: a problem; a speed-ramp fault (stays ARMED): none.
    log.write_text("\n".join([*cmds(0.0, 1, 100), state(0.0, 2), *cmds(0.002, 1, 100)]) + "\n")
    assert torque_off_problems(cut, log)[0] == ["a torque-off fault that the bus never showed as FAULT/ESTOP with wheel commands"]
    assert torque_off_problems({"faults": [{"kind": "pedals_timeout", "action": "speed_to_zero"}]}, log)[0] == []
    log.write_text("(1.0) can0\n")
    try:
        largest_gaps(log)
    except ValueError as e:
        assert "not a candump -l line" in str(e)
    else:
        raise AssertionError("a bad line was read")
