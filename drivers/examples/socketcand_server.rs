//! A socketcand server on an in-process bus, for python-can and other processes to join.
//!
//! Usage: `cargo run -p wipcar-drivers --example socketcand_server -- [--listen 127.0.0.1:0]
//! [--bus can0] [--responder] [--log FILE]`
//!
//! Prints `listening HOST:PORT` on stdout once bound, then serves until stdin is closed (or
//! the process is killed). `--responder` adds an in-process node that answers every standard
//! frame with id 0x600..=0x6FF by a frame with id + 0x100 and every data byte inverted (so a
//! remote client can check both directions against a Rust peer). `--log FILE` records
//! everything on the bus as a candump `-l` log.

use std::io::{Read, Write};

use anyhow::{Context, bail};
use wipcar_drivers::candump::Recorder;
use wipcar_drivers::{CanBus, CanFrame, CanId, InprocBus, MonotonicClock, SocketcandServer};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    let mut listen = "127.0.0.1:0".to_string();
    let mut bus_name = "can0".to_string();
    let mut responder = false;
    let mut log: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--listen" => listen = args.next().context("--listen needs HOST:PORT")?,
            "--bus" => bus_name = args.next().context("--bus needs a name")?,
            "--responder" => responder = true,
            "--log" => log = Some(args.next().context("--log needs a file")?),
            other => bail!("unknown argument {other:?} (see the example's doc comment)"),
        }
    }
    let bus = InprocBus::new(MonotonicClock::shared());
    let server = SocketcandServer::bind(&listen, bus.clone(), &bus_name).await?;
    if responder {
        let h = bus.handle();
        tokio::spawn(async move {
            loop {
                let rx = match h.recv().await {
                    Ok(rx) => rx,
                    Err(e) => {
                        tracing::warn!(error = %e, "responder");
                        continue;
                    }
                };
                if let CanId::Standard(id @ 0x600..=0x6FF) = rx.frame.id() {
                    let mut data = [0u8; 8];
                    let n = rx.frame.len();
                    for (d, s) in data.iter_mut().zip(rx.frame.data()) {
                        *d = !s;
                    }
                    if let Ok(answer) = CanFrame::new(CanId::Standard(id + 0x100), &data[..n])
                        && let Err(e) = h.send(answer).await
                    {
                        tracing::warn!(error = %e, "responder send");
                    }
                }
            }
        });
    }
    let recorder = match &log {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| format!("create {path}"))?;
            let rec = Recorder::new(bus.handle(), std::io::BufWriter::new(file), &bus_name);
            Some(tokio::spawn(rec.run_until_closed()))
        }
        None => None,
    };
    println!("listening {}", server.local_addr());
    std::io::stdout().flush()?;
    // Serve until stdin closes: the parent test ends us by closing the pipe.
    let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
    std::thread::spawn(move || {
        let mut sink = [0u8; 256];
        let mut stdin = std::io::stdin();
        while matches!(stdin.read(&mut sink), Ok(n) if n > 0) {}
        let _ = done_tx.send(());
    });
    let _ = done_rx.await;
    drop(server);
    if let Some(task) = recorder {
        task.abort();
    }
    Ok(())
}
