//! Decode + E2E check of every wipcar.dbc message (the receive hot path of the gateway).
//!
//! Each iteration takes the next of 15 pre-built frames (consecutive counters, so the receiver
//! stays `Valid` and really checks sequence and CRC), runs `E2eReceiver::check` and
//! `MessageCodec::decode` into a reused buffer. `bench/dbc.sh` reads the medians from
//! criterion's estimates and compares them with cantools (tests/python/dbc_bench.py).
#![allow(missing_docs)]

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use wipcar_dbc::{CanFrame, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender, MessageCodec};

/// 15 protected frames of `codec` with consecutive counters and varying values.
fn frames(codec: &MessageCodec) -> Vec<CanFrame> {
    let mut tx = E2eSender::new(codec).expect("E2E message");
    (0..15)
        .map(|k| {
            let mut v = codec.initial_values();
            for (i, s) in codec.signals().iter().enumerate() {
                if let (Some(lo), Some(hi)) = (s.minimum(), s.maximum())
                    && s.name() != "COUNTER"
                    && s.name() != "CHECKSUM"
                {
                    // A value inside the range that changes from frame to frame.
                    let x = lo + (hi - lo) * (f64::from(k) + 0.5) / 15.0;
                    v[i] = (x / s.factor()).round() * s.factor();
                }
            }
            let mut f = codec.encode(&v).expect("in-range values encode");
            tx.protect(&mut f).expect("own frame");
            f
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let db = Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/wipcar.dbc"))
        .expect("wipcar.dbc loads");
    let mut group = c.benchmark_group("dbc_decode_e2e");
    group.throughput(Throughput::Elements(1));
    let mut all = Vec::new();
    for codec in db.messages() {
        let fs = frames(codec);
        let mut rx = E2eReceiver::new(codec, E2eConfig::default()).expect("E2E message");
        let cycle = codec.cycle_time().expect("cycle time");
        let mut out = vec![0.0; codec.signal_count()];
        let (mut i, mut t) = (0usize, Duration::ZERO);
        group.bench_function(codec.name(), |b| {
            b.iter(|| {
                let f = &fs[i % fs.len()];
                i += 1;
                t += cycle;
                let check = rx.check(black_box(f), t);
                if check == E2eCheck::Ok {
                    codec.decode(f, &mut out).expect("decodes");
                }
                black_box((check, out[out.len() - 1]))
            })
        });
        assert_eq!(
            rx.stats().wrong_crc + rx.stats().wrong_sequence,
            0,
            "{}",
            codec.name()
        );
        all.push((codec.clone(), fs));
    }
    // Every message in turn, as on the bus: one iteration = one frame of each message.
    let mut rxs: Vec<E2eReceiver> = all
        .iter()
        .map(|(c, _)| E2eReceiver::new(c, E2eConfig::default()).expect("E2E message"))
        .collect();
    let mut out = vec![0.0; db.max_signal_count()];
    let (mut i, mut t) = (0usize, Duration::ZERO);
    group.throughput(Throughput::Elements(all.len() as u64));
    group.bench_function("all_messages", |b| {
        b.iter(|| {
            t += Duration::from_millis(2);
            let mut ok = 0u32;
            for ((codec, fs), rx) in all.iter().zip(rxs.iter_mut()) {
                let f = &fs[i % fs.len()];
                if rx.check(black_box(f), t) == E2eCheck::Ok {
                    codec.decode(f, &mut out).expect("decodes");
                    ok += 1;
                }
            }
            i += 1;
            black_box((ok, out[0]))
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    // Short by default (9 benchmarks); the command line (`-- --measurement-time 5`) overrides.
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
