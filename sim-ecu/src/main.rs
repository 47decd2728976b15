//! The `wipcar-sim-ecu` binary (the real-time driver lands in a later commit).

fn main() {}
