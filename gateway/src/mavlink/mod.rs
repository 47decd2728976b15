//! MAVLink telemetry, parameters and commands for ground-station software (issue 5).
