"""Why a wall-clock run faulted: the evidence a benchmark needs before it calls a fault the host's.

On the wall clock the production timeouts are live: when the host delays the vehicle's frames
past a timeout, the gateway must fault and take the torque off, as on a vehicle. So a fault in a
wall-clock benchmark is not by itself an error. It is a functional error when nothing explains
it: no host stall seen by the gateway's stall detector, and no gap in the recorded traffic of the
input that timed out at least as long as that input's timeout.

The gap is measured on the vehicle's recording (can.log of a two-process run, the vehicle's own
send and receive times). A gap there is a delay the gateway could only see as long or longer, so
it justifies the fault; a delay on the gateway's side alone (its reader thread not scheduled
while its stall detector ran) is the one cause this cannot see, and such a run fails loudly with
the figures, for someone to look at.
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
DEFAULT_TIMEOUTS_MS = {"imu_ms": 10.0, "wheel_ms": 10.0, "pedals_ms": 100.0}


def largest_gaps(can_log):
    """Largest interval between consecutive frames of each id in a candump -l log, in ms."""
    last, gaps = {}, collections.defaultdict(float)
    with open(can_log) as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if len(parts) < 3 or "#" not in parts[2]:
                raise ValueError(f"{can_log}:{n}: not a candump -l line: {line!r}")
            t = float(parts[0].strip("()"))
            fid = int(parts[2].split("#", 1)[0], 16)
            if fid in last:
                gaps[fid] = max(gaps[fid], (t - last[fid]) * 1e3)
            last[fid] = t
    return gaps


def explain(summary, can_log, timeouts_ms=None):
    """(justified, text) for a wall-clock run's summary.json and its vehicle-side can.log.

    justified is True when the run has no fault, or when its first fault (the later ones follow
    from the torque going off) is explained by a host stall or by a gap in its input's frames at
    least as long as its timeout.
    """
    timeouts_ms = {**DEFAULT_TIMEOUTS_MS, **(timeouts_ms or {})}
    faults = summary["faults"]
    stalls = summary["clock"]["stalls"]
    if not faults:
        return True, "no fault"
    first = faults[0]["kind"]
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
    return False, figures + ": nothing on the host explains it"


def selftest(tmp):
    """Both verdicts on made-up runs: the rule can say no, and says why."""
    import pathlib

    log = pathlib.Path(tmp) / "wall_faults_selftest.log"
    # IMU_TILT every 2 ms, then 10.4 ms apart once (the CI run of 229cbe1); wheels every 2 ms.
    ts = [i * 0.002 for i in range(50)] + [0.098 + 0.0104 + i * 0.002 for i in range(50)]
    lines = [f"({100 + t:.6f}) can0 080#{'00' * 8}" for t in ts]
    lines += [f"({100 + i * 0.002:.6f}) can0 120#{'00' * 8}" for i in range(100)]
    log.write_text("\n".join(sorted(lines)) + "\n")
    assert abs(largest_gaps(log)[0x080] - 10.4) < 1e-6, largest_gaps(log)
    quiet = {"clock": {"stalls": 0}}
    assert explain({**quiet, "faults": []}, log)[0]
    assert explain({**quiet, "faults": [{"kind": "imu_timeout"}]}, log)[0]
    assert not explain({**quiet, "faults": [{"kind": "wheel_left_timeout"}]}, log)[0]
    assert not explain({**quiet, "faults": [{"kind": "imu_timeout"}]}, log, {"imu_ms": 11.0})[0]
    assert not explain({**quiet, "faults": [{"kind": "overrun"}]}, log)[0]
    assert explain({"clock": {"stalls": 1}, "faults": [{"kind": "overrun"}]}, log)[0]
    log.write_text("(1.0) can0\n")
    try:
        largest_gaps(log)
    except ValueError as e:
        assert "not a candump -l line" in str(e)
    else:
        raise AssertionError("a bad line was read")
