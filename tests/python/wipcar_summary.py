"""Reading wipcar's summary.json, old and new.

summary.json's `clock` is a block `{"mode": "lockstep" | "wall", "pace", "real_time_factor",
"stalls", "longest_stall_ms"}`; summaries written before the lockstep clocks have a string there
(`"virtual"`: the demo in virtual time, unpaced; `"real"`: the real-time demo) and no
`bus.transport`. `clock_block` gives the block for either, with None where an old file has no
figure, so tools read both.
"""

from __future__ import annotations

_OLD_MODES = {"virtual": "lockstep", "real": "wall"}


def clock_block(summary: dict) -> dict:
    """The summary's clock block; an old string is mapped to the block it means."""
    c = summary.get("clock")
    if isinstance(c, dict):
        return c
    if isinstance(c, str) and c in _OLD_MODES:
        return {"mode": _OLD_MODES[c], "pace": None, "real_time_factor": None, "stalls": None, "longest_stall_ms": None}
    raise ValueError(f"summary.json: clock {c!r} is neither a clock block nor an old 'virtual'/'real'")


if __name__ == "__main__":
    # Self-check (run by CI stage 60): both forms, and a bad one refused.
    new = {"clock": {"mode": "wall", "pace": None, "real_time_factor": 1.0, "stalls": 2, "longest_stall_ms": 12.0}}
    assert clock_block(new) is new["clock"]
    assert clock_block({"clock": "virtual"})["mode"] == "lockstep"
    assert clock_block({"clock": "real"})["mode"] == "wall" and clock_block({"clock": "real"})["stalls"] is None
    try:
        clock_block({"clock": "sundial"})
    except ValueError as e:
        assert "sundial" in str(e)
    else:
        raise AssertionError("a bad clock was accepted")
    print("wipcar_summary: old and new summary.json clocks read")
