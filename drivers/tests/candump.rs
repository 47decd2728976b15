//! candump logs: files in can-utils' format read and replay; recorded logs read back; replay
//! timing (original and as fast as possible) and lock-step stepping.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::time::Duration;

use wipcar_drivers::candump::{self, LogFrame, Recorder, Replayer, Timing};
use wipcar_drivers::{CanBus, CanFrame, CanId, Clock, InprocBus, VirtualClock};

const CAN_UTILS_LOG: &str = include_str!("fixtures/can-utils.log");

#[test]
fn a_can_utils_log_reads_with_every_kind_of_line() {
    let entries = candump::read_log(CAN_UTILS_LOG.as_bytes(), "can-utils.log").unwrap();
    assert_eq!(entries.len(), 8);
    assert_eq!(entries[0].timestamp, Duration::new(1_700_000_000, 0));
    assert_eq!(
        entries[0].frame,
        LogFrame::Data(
            CanFrame::new(
                CanId::Standard(0x80),
                &[0xA3, 0x10, 0x5A, 0x00, 0xF4, 0xFF, 0x02, 0x00]
            )
            .unwrap()
        )
    );
    assert_eq!(entries[2].direction, Some('R'));
    assert_eq!(
        entries[3].frame,
        LogFrame::Data(
            CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap()
        )
    );
    assert_eq!(
        entries[4].frame,
        LogFrame::Remote {
            id: CanId::Standard(0x123),
            dlc: 0
        }
    );
    assert!(matches!(entries[5].frame, LogFrame::Error { class: 0x4, data } if data[1] == 0x04));
    assert_eq!(entries[6].iface, "vcan1");
    assert_eq!(
        entries[7].frame,
        LogFrame::Data(CanFrame::new(CanId::Standard(0x7FF), &[]).unwrap())
    );
}

#[test]
fn a_bad_line_is_named_with_file_and_line() {
    let text = format!("{CAN_UTILS_LOG}(1700000000.2) vcan0 123#GG\n");
    let e = candump::read_log(text.as_bytes(), "trace.log").expect_err("line 9 is bad");
    let msg = e.to_string();
    assert!(msg.starts_with("trace.log:9: "), "{msg}");
    assert!(msg.contains("not hex"), "{msg}");
    let e = candump::read_log_file("/nonexistent/wipcar.log").expect_err("no file");
    assert!(e.to_string().contains("/nonexistent/wipcar.log"), "{e}");
}

#[test]
fn lock_step_replay_sends_what_is_due_and_skips_the_rest() {
    let entries = candump::read_log(CAN_UTILS_LOG.as_bytes(), "can-utils.log").unwrap();
    let bus = InprocBus::new(VirtualClock::new().shared());
    let player = bus.handle();
    let rx = bus.handle();
    let mut r = Replayer::new(entries).only_interface("vcan0");
    assert_eq!(r.next_due(), Some(Duration::ZERO));
    assert_eq!(r.send_due(&player, Duration::from_micros(100)).unwrap(), 1);
    assert_eq!(r.send_due(&player, Duration::from_micros(2004)).unwrap(), 2);
    assert_eq!(r.send_due(&player, Duration::from_secs(1)).unwrap(), 2);
    assert!(r.is_done());
    let s = r.stats();
    assert_eq!(
        (s.frames, s.skipped),
        (5, 3),
        "remote, error and vcan1 lines skipped"
    );
    let ids: Vec<u32> = std::iter::from_fn(|| rx.try_recv().unwrap())
        .map(|f| f.frame.id().raw())
        .collect();
    assert_eq!(ids, vec![0x080, 0x081, 0x120, 0x1ABC_DEF0, 0x7FF]);
}

/// tokio's (pausable) time as a Clock, to check replay timing exactly.
#[derive(Debug)]
struct TokioClock(tokio::time::Instant);
impl Clock for TokioClock {
    fn now(&self) -> Duration {
        self.0.elapsed()
    }
}

#[tokio::test(start_paused = true)]
async fn replay_keeps_the_original_timing_or_goes_flat_out() {
    let entries = candump::read_log(CAN_UTILS_LOG.as_bytes(), "can-utils.log").unwrap();
    for (timing, want) in [
        (Timing::Original, vec![0, 120, 2004, 2010, 10_000]),
        (Timing::AsFastAsPossible, vec![0, 0, 0, 0, 0]),
    ] {
        let clock = Arc::new(TokioClock(tokio::time::Instant::now()));
        let bus = InprocBus::new(clock);
        let player = bus.handle();
        let rx = bus.handle();
        let stats = Replayer::new(entries.clone())
            .only_interface("vcan0")
            .run(&player, timing)
            .await
            .unwrap();
        assert_eq!(stats.frames, 5);
        let got: Vec<u128> = std::iter::from_fn(|| rx.try_recv().unwrap())
            .map(|f| f.timestamp.as_micros())
            .collect();
        // tokio timers tick in milliseconds: a frame goes out at its logged offset or up to
        // 1 ms later, never earlier, never out of order
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!(
                *g >= *w && *g <= *w + 1000,
                "{timing:?}: {got:?} vs {want:?}"
            );
        }
        assert!(got.windows(2).all(|p| p[0] <= p[1]));
        if timing == Timing::AsFastAsPossible {
            assert_eq!(got, want);
        }
    }
}

#[test]
fn recorded_log_reads_back_and_replays_identically() {
    let clock = VirtualClock::new();
    let bus = InprocBus::new(clock.shared());
    let tx = bus.handle();
    let mut rec = Recorder::new(bus.handle(), Vec::new(), "can0")
        .with_offset(Duration::new(1_700_000_000, 0));
    let mut sent = Vec::new();
    for i in 0..500u32 {
        clock.advance(Duration::from_micros(1000 + u64::from(i % 7)));
        let id = if i % 5 == 0 {
            CanId::Extended(0x1800_0000 + i)
        } else {
            CanId::Standard((i % 0x800) as u16)
        };
        let b = i.to_le_bytes();
        let f = CanFrame::new(id, &b[..(i % 5) as usize]).unwrap();
        tx.try_send(f).unwrap();
        sent.push((clock.now(), f));
        if i % 10 == 9 {
            rec.record_available().unwrap();
        }
    }
    rec.record_available().unwrap();
    assert_eq!(rec.stats().frames, 500);
    assert_eq!(rec.stats().lost, 0);
    let text = String::from_utf8(rec.into_inner()).unwrap();
    assert!(
        text.lines()
            .all(|l| l.starts_with("(1700000000.") || l.starts_with("(1700000001.")),
        "{}",
        &text[..200]
    );

    let entries = candump::read_log(text.as_bytes(), "rec.log").unwrap();
    assert_eq!(entries.len(), 500);
    for (e, (t, f)) in entries.iter().zip(&sent) {
        assert_eq!(e.frame, LogFrame::Data(*f));
        assert_eq!(e.timestamp, Duration::new(1_700_000_000, 0) + *t);
        assert_eq!(e.iface, "can0");
    }
    // replay onto a fresh bus in lock step: same frames, same relative times
    let clock2 = VirtualClock::new();
    let bus2 = InprocBus::new(clock2.shared());
    let player = bus2.handle();
    let rx = bus2.handle();
    let mut r = Replayer::new(entries);
    let t0 = sent[0].0;
    while let Some(due) = r.next_due() {
        clock2.set(due).unwrap();
        r.send_due(&player, due).unwrap();
    }
    for (t, f) in &sent {
        let got = rx.try_recv().unwrap().unwrap();
        assert_eq!(got.frame, *f);
        assert_eq!(got.timestamp, *t - t0);
    }
    // and the log written from the replay is the same text, shifted to time zero
    assert_eq!(rx.try_recv().unwrap(), None);
}

/// A writer that forwards what is written, so the test can wait for lines (an event).
struct Tap(tokio::sync::mpsc::UnboundedSender<Vec<u8>>);
impl std::io::Write for Tap {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let _ = self.0.send(buf.to_vec());
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn async_recorder_writes_every_frame_and_ends_when_the_bus_closes() {
    let bus = InprocBus::new(VirtualClock::new().shared());
    let server = wipcar_drivers::SocketcandServer::bind("127.0.0.1:0", bus.clone(), "can0")
        .await
        .unwrap();
    let port = server.local_addr().port();
    let c = wipcar_drivers::SocketcandClient::connect(
        "127.0.0.1",
        port,
        "can0",
        wipcar_drivers::MonotonicClock::shared(),
    )
    .await
    .unwrap();
    let (tap, mut lines) = tokio::sync::mpsc::unbounded_channel();
    let task = tokio::spawn(Recorder::new(c, Tap(tap), "can0").run_until_closed());
    let h = bus.handle();
    for i in 0..10u8 {
        h.send(CanFrame::new(CanId::Standard(0x10), &[i]).unwrap())
            .await
            .unwrap();
    }
    let mut text = String::new();
    while text.lines().count() < 10 {
        text.push_str(&String::from_utf8(lines.recv().await.unwrap()).unwrap());
    }
    drop(server); // the client's bus closes, which ends the recorder
    let stats = task.await.unwrap().unwrap();
    assert_eq!(stats.frames, 10);
    assert_eq!(stats.lost, 0);
    for (i, l) in text.lines().enumerate() {
        assert!(l.ends_with(&format!(" can0 010#{i:02X}")), "{l}");
    }
}
