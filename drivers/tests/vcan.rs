//! SocketCAN on a real vcan interface. Built only with `--features vcan-tests`; needs `vcan0`
//! up (or the interface named by `$WIPCAR_VCAN`): in the QEMU guest of tests/vcan-vm, or on a
//! Linux host after `sudo scripts/vcan-setup.sh`. Run:
//! `cargo test -p wipcar-drivers --features vcan-tests --release --test vcan`.
//!
//! Each test uses its own id block and kernel filters, so the tests can share one interface
//! even when run in parallel.
#![cfg(feature = "vcan-tests")]
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::time::Duration;

use socketcan::SocketOptions;
use wipcar_drivers::{
    Bus, BusState, CanBus, CanFrame, CanId, Clock, IdFilter, MonotonicClock, OpenOptions,
    SharedClock, SocketCanBus,
};

fn iface() -> String {
    std::env::var("WIPCAR_VCAN").unwrap_or_else(|_| "vcan0".to_string())
}

fn open(clock: &SharedClock, base: u16) -> SocketCanBus {
    let b = SocketCanBus::open(&iface(), clock.clone())
        .unwrap_or_else(|e| panic!("{e} (is {} up? sudo scripts/vcan-setup.sh)", iface()));
    b.set_filters(&[IdFilter::masked(CanId::Standard(base), 0x700)])
        .unwrap();
    b
}

fn std_frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(CanId::Standard(id), data).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_send_receive_with_kernel_timestamps() {
    let clock = MonotonicClock::shared();
    let a = open(&clock, 0x100);
    let b = open(&clock, 0x100);
    let before = clock.now();
    let f = std_frame(0x123, &[1, 2, 3, 4, 5, 6, 7, 8]);
    a.send(f).await.unwrap();
    let rx = tokio::time::timeout(Duration::from_secs(5), b.recv())
        .await
        .unwrap()
        .unwrap();
    let after = clock.now();
    assert_eq!(rx.frame, f);
    assert!(rx.kernel.is_some(), "{rx:?}");
    // the receive time (the read's, on the monotonic clock) lies within the send/receive
    // window, and the kernel's stamp is kept beside it
    assert!(
        rx.timestamp >= before && rx.timestamp <= after,
        "{:?} not in [{before:?}, {after:?}]",
        rx.timestamp
    );
    assert_eq!(a.try_recv().unwrap(), None, "no own frames unless asked");
    assert_eq!(b.status().rx_frames, 1);
    assert_eq!(a.status().tx_frames, 1);

    // timestamps do not decrease over a run of frames
    for i in 0..200u16 {
        a.send(std_frame(0x100 + (i % 0x100), &i.to_le_bytes()))
            .await
            .unwrap();
    }
    let mut last = Duration::ZERO;
    for i in 0..200u16 {
        let rx = b.recv().await.unwrap();
        assert_eq!(rx.frame.data(), &i.to_le_bytes());
        assert!(rx.timestamp >= last, "timestamp went back at frame {i}");
        last = rx.timestamp;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_receive_own_only_when_asked() {
    let clock = MonotonicClock::shared();
    let own = SocketCanBus::open_with(&iface(), clock.clone(), true).unwrap();
    own.set_filters(&[IdFilter::masked(CanId::Standard(0x200), 0x700)])
        .unwrap();
    let f = std_frame(0x2AA, &[0xAA]);
    own.send(f).await.unwrap();
    let rx = tokio::time::timeout(Duration::from_secs(5), own.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(rx.frame, f);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_kernel_filters_select_frames() {
    let clock = MonotonicClock::shared();
    let tx = open(&clock, 0x300);
    let all = SocketCanBus::open(&iface(), clock.clone()).unwrap();
    all.set_filters(&[
        IdFilter::masked(CanId::Standard(0x300), 0x700),
        IdFilter::exact(CanId::Extended(0x1300_0001)),
    ])
    .unwrap();
    let only = SocketCanBus::open(&iface(), clock.clone()).unwrap();
    only.set_filters(&[
        IdFilter::exact(CanId::Standard(0x323)),
        IdFilter::exact(CanId::Extended(0x1300_0001)),
    ])
    .unwrap();
    let none = SocketCanBus::open(&iface(), clock.clone()).unwrap();
    none.set_filters(&[]).unwrap();

    let sent = [
        std_frame(0x300, &[0]),
        std_frame(0x323, &[1]),
        CanFrame::new(CanId::Extended(0x323), &[2]).unwrap(), // same number, other format
        CanFrame::new(CanId::Extended(0x1300_0001), &[3]).unwrap(),
        std_frame(0x3FF, &[4]), // sentinel
    ];
    for f in sent {
        tx.send(f).await.unwrap();
    }
    // `all` sees everything of its block, in order; once it has the sentinel, the kernel has
    // delivered every frame to every socket.
    for want in [sent[0], sent[1], sent[3], sent[4]] {
        assert_eq!(all.recv().await.unwrap().frame, want);
    }
    assert_eq!(only.try_recv().unwrap().map(|r| r.frame), Some(sent[1]));
    assert_eq!(only.try_recv().unwrap().map(|r| r.frame), Some(sent[3]));
    assert_eq!(
        only.try_recv().unwrap(),
        None,
        "the extended 0x323 and the others were filtered"
    );
    assert_eq!(
        none.try_recv().unwrap(),
        None,
        "an empty filter set receives nothing"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_error_frames_drive_the_bus_state() {
    let clock = MonotonicClock::shared();
    let bus = open(&clock, 0x400);
    assert_eq!(
        bus.error_filter().unwrap(),
        0x1FFF_FFFF,
        "all error classes enabled"
    );
    assert_eq!(bus.state(), BusState::ErrorActive);
    // vcan has no controller: inject error frames the way can-utils' canerrsim does.
    let raw = socketcan::tokio::CanSocket::open(&iface()).unwrap();
    let err = |class: u32, data: [u8; 8]| {
        socketcan::CanFrame::Error(socketcan::CanErrorFrame::new_error(class, &data).unwrap())
    };
    let sentinel = |b: u8| {
        socketcan::CanFrame::Data(
            <socketcan::CanDataFrame as socketcan::EmbeddedFrame>::new(
                socketcan::StandardId::new(0x4FF).unwrap(),
                &[b],
            )
            .unwrap(),
        )
    };
    // controller problem: TX passive, counters 135/0
    raw.write_frame(err(0x004 | 0x200, [0, 0x20, 0, 0, 0, 0, 135, 0]))
        .await
        .unwrap();
    raw.write_frame(sentinel(1)).await.unwrap();
    assert_eq!(bus.recv().await.unwrap().frame.data(), &[1]);
    let s = bus.status();
    assert_eq!(s.state, BusState::ErrorPassive);
    assert_eq!(s.tx_error_counter, 135);
    assert_eq!(s.error_frames, 1);
    // bus off
    raw.write_frame(err(0x040, [0; 8])).await.unwrap();
    raw.write_frame(sentinel(2)).await.unwrap();
    assert_eq!(bus.recv().await.unwrap().frame.data(), &[2]);
    assert_eq!(bus.state(), BusState::BusOff);
    assert_eq!(bus.status().bus_off_events, 1);
    // restarted
    raw.write_frame(err(0x100, [0; 8])).await.unwrap();
    raw.write_frame(sentinel(3)).await.unwrap();
    assert_eq!(bus.recv().await.unwrap().frame.data(), &[3]);
    assert_eq!(bus.state(), BusState::ErrorActive);
    let _ = raw.error_filter();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_two_sockets_carry_100k_frames_none_lost() {
    const N: u32 = 100_000;
    const WINDOW: u32 = 100; // well below what a default socket buffer holds
    let clock = MonotonicClock::shared();
    let tx = Arc::new(open(&clock, 0x500));
    let rx = Arc::new(open(&clock, 0x500));
    rx.set_recv_buffer(1 << 20).unwrap();
    let (ack_tx, mut ack_rx) = tokio::sync::mpsc::unbounded_channel::<u32>();
    let reader = {
        let rx = rx.clone();
        tokio::spawn(async move {
            for i in 0..N {
                let got = tokio::time::timeout(Duration::from_secs(10), rx.recv())
                    .await
                    .unwrap_or_else(|_| panic!("frame {i} never came (lost?)"))
                    .unwrap();
                assert_eq!(
                    got.frame.data(),
                    &i.to_le_bytes(),
                    "frame {i} lost or reordered"
                );
                if (i + 1).is_multiple_of(WINDOW) {
                    ack_tx.send(i + 1).unwrap();
                }
            }
        })
    };
    for i in 0..N {
        tx.send(std_frame(0x500 + (i % 0x100) as u16, &i.to_le_bytes()))
            .await
            .unwrap();
        if (i + 1).is_multiple_of(WINDOW) {
            assert_eq!(ack_rx.recv().await, Some(i + 1));
        }
    }
    reader.await.unwrap();
    assert_eq!(rx.status().rx_frames, u64::from(N));
    assert_eq!(rx.try_recv().unwrap(), None);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_bus_opens_from_the_interface_name() {
    let opts = OpenOptions::default();
    let a = Bus::open(&iface(), &opts).await.unwrap();
    let b = Bus::open(&iface(), &opts).await.unwrap();
    assert!(matches!(a, Bus::SocketCan(_)));
    b.set_filters(&[IdFilter::masked(CanId::Standard(0x600), 0x700)])
        .unwrap();
    a.set_filters(&[]).unwrap();
    let f = std_frame(0x601, &[6]);
    a.send(f).await.unwrap();
    assert_eq!(b.recv().await.unwrap().frame, f);
    let e = Bus::open("wipcarnone9", &opts)
        .await
        .expect_err("no such interface");
    assert!(e.to_string().contains("wipcarnone9"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_blocking_receive_and_try_recv_stamp_the_read_and_keep_the_kernel_stamp() {
    let clock = MonotonicClock::shared();
    let a = Arc::new(open(&clock, 0x600));
    let b = Arc::new(open(&clock, 0x600));
    // A quiet bus: the wait lasts its timeout and ends with None.
    let (b2, a2, c2) = (b.clone(), a.clone(), clock.clone());
    tokio::task::spawn_blocking(move || {
        let t0 = std::time::Instant::now();
        assert_eq!(b2.recv_timeout(Duration::from_millis(30)).unwrap(), None);
        assert!(
            t0.elapsed() >= Duration::from_millis(30),
            "{:?}",
            t0.elapsed()
        );
        // A frame sent while blocked wakes the wait; its receive time is the read's, between
        // the start of the wait and the time read just after it.
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            a2.try_send(std_frame(0x601, &[1])).unwrap();
        });
        let before = c2.now();
        let rx = b2.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
        let woke = c2.now();
        assert_eq!(rx.frame, std_frame(0x601, &[1]));
        assert!(
            rx.timestamp >= before && rx.timestamp <= woke,
            "{rx:?} not in [{before:?}, {woke:?}]"
        );
        sender.join().unwrap();
    })
    .await
    .unwrap();
    // try_recv: a frame already queued 30 ms. Its receive time is the read's, on the
    // monotonic clock (what freshness is judged on); the kernel's wall-clock stamp is kept
    // apart, with the 30 ms the frame waited in the kernel.
    let wall_before = std::time::SystemTime::now();
    a.send(std_frame(0x602, &[2])).await.unwrap();
    let sent = clock.now();
    tokio::time::sleep(Duration::from_millis(30)).await;
    let read_from = clock.now();
    let rx = b.try_recv().unwrap().expect("queued frame");
    let read_by = clock.now();
    assert_eq!(rx.frame, std_frame(0x602, &[2]));
    assert!(
        rx.timestamp >= read_from && rx.timestamp <= read_by,
        "try_recv's receive time {:?} is not the read's [{read_from:?}, {read_by:?}] (sent at {sent:?})",
        rx.timestamp
    );
    let kernel = rx.kernel.expect("SocketCAN keeps the kernel's stamp");
    assert!(kernel.wall >= wall_before, "{kernel:?} before the send");
    assert!(
        kernel.waited >= Duration::from_millis(25) && kernel.waited <= Duration::from_secs(2),
        "waited in the kernel {:?}, slept 30 ms",
        kernel.waited
    );
    assert_eq!(b.try_recv().unwrap(), None);
}

/// The CAN FD interface of the guest: `vcan1`, MTU 72 (`CANFD_MTU`), or `$WIPCAR_VCAN_FD`.
fn fd_iface() -> String {
    std::env::var("WIPCAR_VCAN_FD").unwrap_or_else(|_| "vcan1".to_string())
}

fn fd_frame(id: CanId, data: &[u8], brs: bool, esi: bool) -> CanFrame {
    CanFrame::new_fd(id, data, wipcar_dbc::FdFlags { brs, esi }).unwrap()
}

/// FD frames of every FD length, both flags and both id kinds cross a vcan of FD MTU with
/// their bytes and flags, mixed with classic frames on the same sockets.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_fd_frames_cross_an_fd_interface_with_their_flags() {
    let clock = MonotonicClock::shared();
    let open_fd = || {
        let b = SocketCanBus::open(&fd_iface(), clock.clone()).unwrap_or_else(|e| {
            panic!(
                "{e} (is {} up with mtu 72? see tests/vcan-vm/guest/init)",
                fd_iface()
            )
        });
        b.set_filters(&[
            IdFilter::masked(CanId::Standard(0x700), 0x700),
            IdFilter::masked(CanId::Extended(0x1870_0000), 0x1FFF_0000),
        ])
        .unwrap();
        b
    };
    let (a, b) = (open_fd(), open_fd());
    let mut sent = Vec::new();
    for (k, &len) in wipcar_dbc::FD_LENGTHS.iter().enumerate() {
        let data: Vec<u8> = (0..len).map(|i| (i * 7 + k) as u8).collect();
        let id = if k % 2 == 0 {
            CanId::Standard(0x700 + k as u16)
        } else {
            CanId::Extended(0x1870_0000 + k as u32)
        };
        sent.push(fd_frame(id, &data, k % 3 != 0, k % 4 == 1));
        if len <= 8 {
            sent.push(CanFrame::new(id, &data).unwrap());
        }
    }
    for f in &sent {
        a.send(*f).await.unwrap();
    }
    for f in &sent {
        let rx = tokio::time::timeout(Duration::from_secs(5), b.recv())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(rx.frame, *f, "FD {:?}", f.fd_flags());
    }
    assert_eq!(b.status().rx_frames, sent.len() as u64);
}

/// An FD frame on an interface of classic MTU is a send error naming the interface (the
/// kernel refuses it), and the socket goes on with classic frames.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_fd_frame_on_a_classic_interface_is_a_send_error() {
    let clock = MonotonicClock::shared();
    let a = open(&clock, 0x700);
    let b = open(&clock, 0x700);
    let e = a
        .send(fd_frame(CanId::Standard(0x701), &[1; 12], true, false))
        .await
        .expect_err("vcan0 has the classic MTU");
    assert!(
        e.to_string()
            .contains(&format!("SocketCAN {}: send", iface())),
        "{e}"
    );
    let f = std_frame(0x702, &[2]);
    a.send(f).await.unwrap();
    assert_eq!(b.recv().await.unwrap().frame, f);
}

/// can-utils and this crate agree on FD frames: `cansend` given the `ID##FDATA` text that
/// [`candump::format_line`] writes puts that frame on the bus, and the line `candump -L` logs
/// for a frame this crate sent parses ([`candump::parse_line`]) back to it (candump may add
/// the kernel's `CANFD_FDF` bit to the flags digit, which the parser ignores).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vcan_fd_frames_agree_with_can_utils_cansend_and_candump() {
    use wipcar_drivers::candump::{LogFrame, format_line, parse_line};
    let clock = MonotonicClock::shared();
    let bus = SocketCanBus::open(&fd_iface(), clock.clone()).unwrap();
    bus.set_filters(&[IdFilter::masked(CanId::Standard(0x7E0), 0x7F0)])
        .unwrap();
    let frame_text = |f: &CanFrame| {
        let mut line = String::new();
        format_line(&mut line, Duration::ZERO, "x", f);
        line.split_whitespace().nth(2).unwrap().to_owned()
    };
    // this crate's text -> cansend -> this crate.
    for f in [
        fd_frame(CanId::Standard(0x7E1), &[0xC3; 48], true, false),
        fd_frame(CanId::Standard(0x7E3), &[1, 2, 3], false, false),
    ] {
        let text = frame_text(&f);
        let status = std::process::Command::new("cansend")
            .args([fd_iface().as_str(), text.as_str()])
            .status()
            .expect("cansend (can-utils) runs");
        assert!(status.success(), "cansend {text}: {status}");
        let rx = tokio::time::timeout(Duration::from_secs(5), bus.recv())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(rx.frame, f, "cansend {text}");
    }
    // this crate -> candump -L -> this crate's parser.
    let mut candump = std::process::Command::new("candump")
        .args(["-L", "-n", "1", &format!("{}:7E2:7FF", fd_iface())])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("candump (can-utils) runs");
    // candump sees only frames sent after it bound its socket: send until it exits after its
    // one frame.
    let f = fd_frame(
        CanId::Standard(0x7E2),
        &(0..64).collect::<Vec<u8>>(),
        true,
        false,
    );
    let out = loop {
        bus.send(f).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        if candump.try_wait().unwrap().is_some() {
            break candump.wait_with_output().unwrap();
        }
    };
    let line = String::from_utf8(out.stdout).unwrap();
    println!("candump -L: {line:?}; format_line: {:?}", frame_text(&f));
    assert_eq!(
        parse_line(line.trim()).unwrap().unwrap().frame,
        LogFrame::Data(f),
        "{line:?}"
    );
}
