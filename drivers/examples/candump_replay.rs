//! Replay a candump log (`candump -l` format, from can-utils or from this crate) onto any bus.
//!
//! Usage: `cargo run -p wipcar-drivers --example candump_replay -- FILE ADDRESS [--fast]
//! [--iface NAME]`
//!
//! `ADDRESS` is what `Bus::open` takes: `vcan0`, `can0`, `tcp://127.0.0.1:29536[/BUS]`.
//! Without `--fast` the original gaps between frames are kept. `--iface` replays only the
//! lines of one interface. Prints what was sent and skipped.

use anyhow::{Context, bail};
use wipcar_drivers::candump::{self, Replayer, Timing};
use wipcar_drivers::{Bus, OpenOptions};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let mut positional = Vec::new();
    let mut timing = Timing::Original;
    let mut iface = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--fast" => timing = Timing::AsFastAsPossible,
            "--iface" => iface = Some(args.next().context("--iface needs a name")?),
            s if s.starts_with("--") => bail!("unknown option {s:?}"),
            _ => positional.push(a),
        }
    }
    let [file, addr] = positional.as_slice() else {
        bail!("usage: candump_replay FILE ADDRESS [--fast] [--iface NAME]");
    };
    let entries = candump::read_log_file(file)?;
    let bus = Bus::open(addr, &OpenOptions::default())
        .await
        .with_context(|| format!("open {addr}"))?;
    let mut player = Replayer::new(entries);
    if let Some(i) = &iface {
        player = player.only_interface(i);
    }
    let stats = player.run(&bus, timing).await?;
    // give the transport's writer time to hand the last frames to the OS before exiting
    if let Bus::Socketcand(c) = &bus {
        c.flush().await?;
    }
    println!(
        "sent {} frames, skipped {} lines",
        stats.frames, stats.skipped
    );
    Ok(())
}
