//! Throughput of the in-process and socketcand TCP transports: frames per second moved from one
//! handle to another (windowed like the 100,000-frame tests so nothing is dropped).
#![allow(missing_docs, clippy::unwrap_used)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use wipcar_drivers::{
    CanBus, CanFrame, CanId, InprocBus, MonotonicClock, SocketcandClient, SocketcandServer,
    VirtualClock,
};

const BATCH: u64 = 10_000;
const WINDOW: u64 = 1000;

fn frame(i: u64) -> CanFrame {
    let b = i.to_le_bytes();
    CanFrame::new(CanId::Standard((i % 0x800) as u16), &b).unwrap()
}

async fn move_frames<A: CanBus + 'static, B: CanBus + 'static>(tx: Arc<A>, rx: Arc<B>, n: u64) {
    let (ack_tx, mut ack_rx) = tokio::sync::mpsc::unbounded_channel();
    let recv = tokio::spawn(async move {
        for i in 0..n {
            let f = rx.recv().await.unwrap();
            assert_eq!(f.frame, frame(i));
            if (i + 1).is_multiple_of(WINDOW) {
                ack_tx.send(()).unwrap();
            }
        }
    });
    for i in 0..n {
        tx.send(frame(i)).await.unwrap();
        if (i + 1).is_multiple_of(WINDOW) {
            ack_rx.recv().await.unwrap();
        }
    }
    recv.await.unwrap();
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let mut g = c.benchmark_group("transport");
    g.throughput(Throughput::Elements(BATCH));
    g.sample_size(20);
    g.measurement_time(Duration::from_secs(5));

    g.bench_function("inproc_lockstep", |b| {
        let clock = VirtualClock::new();
        let bus = InprocBus::new(clock.shared());
        let tx = bus.handle();
        let rx = bus.handle();
        b.iter(|| {
            for i in 0..BATCH {
                tx.try_send(frame(i)).unwrap();
                if (i + 1).is_multiple_of(64) {
                    while rx.try_recv().unwrap().is_some() {}
                }
            }
            while rx.try_recv().unwrap().is_some() {}
        });
    });

    g.bench_function("inproc_tokio", |b| {
        let bus = InprocBus::new(MonotonicClock::shared());
        let tx = Arc::new(bus.handle());
        let rx = Arc::new(bus.handle());
        b.iter(|| rt.block_on(move_frames(tx.clone(), rx.clone(), BATCH)));
    });

    g.bench_function("tcp_socketcand", |b| {
        let (server, tx, rx) = rt.block_on(async {
            let bus = InprocBus::new(MonotonicClock::shared());
            let server = SocketcandServer::bind("127.0.0.1:0", bus, "can0")
                .await
                .unwrap();
            let port = server.local_addr().port();
            let clock = MonotonicClock::shared();
            let tx = SocketcandClient::connect("127.0.0.1", port, "can0", clock.clone())
                .await
                .unwrap();
            let rx = SocketcandClient::connect("127.0.0.1", port, "can0", clock)
                .await
                .unwrap();
            (server, Arc::new(tx), Arc::new(rx))
        });
        b.iter_custom(|iters| {
            let start = Instant::now();
            for _ in 0..iters {
                rt.block_on(move_frames(tx.clone(), rx.clone(), BATCH));
            }
            start.elapsed()
        });
        drop(server);
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
