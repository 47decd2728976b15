//! The hot path allocates nothing: decode, E2E check, encode and protect, including their error
//! paths (a short frame, an out-of-range value), counted by a global allocator wrapper.
#![allow(clippy::unwrap_used)]
// A counting GlobalAlloc needs `unsafe impl`; it only forwards to the system allocator.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use wipcar_dbc::{CanFrame, E2eCheck, E2eConfig, E2eReceiver, E2eSender};

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards every call unchanged to `System`; only counts allocations of this thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(Cell::get)
}

#[test]
fn decode_check_encode_protect_allocate_nothing() {
    let db = common::wipcar();
    let mut setup = Vec::new();
    for codec in db.messages() {
        let values = codec.initial_values();
        let mut bad = values.clone();
        bad[codec.signal_count() - 1] = 1.0e12;
        setup.push((
            codec.clone(),
            E2eSender::new(codec).unwrap(),
            E2eReceiver::new(codec, E2eConfig::default()).unwrap(),
            values,
            bad,
            vec![0.0; codec.signal_count()],
        ));
    }
    let before = allocations();
    let mut ok = 0u32;
    let mut errors = 0u32;
    for k in 0..1000u32 {
        let t = Duration::from_millis(2 * u64::from(k));
        for (codec, tx, rx, values, bad, out) in setup.iter_mut() {
            let mut f = codec.encode(values).unwrap();
            tx.protect(&mut f).unwrap();
            if rx.check(&f, t) == E2eCheck::Ok {
                codec.decode(&f, out).unwrap();
                ok += 1;
            }
            // Error paths.
            let short = CanFrame::new(codec.id(), &f.data()[..3]).unwrap();
            errors += u32::from(codec.decode(&short, out).is_err());
            errors += u32::from(codec.encode(bad).is_err());
            let _ = rx.is_valid(t);
        }
    }
    let used = allocations() - before;
    assert_eq!(ok, 8000);
    assert_eq!(errors, 16000);
    assert_eq!(used, 0, "allocations on the hot path");
}

#[test]
fn decode_bytes_allocates_nothing_on_real_vehicles_dbcs() {
    // CAN FD 64-byte messages and overlaps (gwm), extended multiplexing and signals past the
    // frame (vw_pq): decoded frames and error frames alike.
    for file in [
        "fixtures/opendbc/gwm_haval_h6_phev_2024.dbc",
        "fixtures/opendbc/vw_pq.dbc",
    ] {
        let db = wipcar_dbc::Database::from_path(common::path(file)).unwrap();
        let width = db.max_signal_count();
        let mut out = vec![0.0; width];
        let mut active = vec![false; width];
        let frames: Vec<Vec<u8>> = (0..64u8)
            .map(|k| {
                (0..64u8)
                    .map(|i| i.wrapping_mul(37).wrapping_add(k.wrapping_mul(11)))
                    .collect()
            })
            .collect();
        let before = allocations();
        let (mut ok, mut errors) = (0u32, 0u32);
        for data in &frames {
            for codec in db.messages() {
                match codec.decode_bytes_active(&data[..codec.len()], &mut out, &mut active) {
                    Ok(()) => ok += 1,
                    Err(_) => errors += 1,
                }
            }
        }
        assert_eq!(allocations() - before, 0, "{file}: decode_bytes allocated");
        assert!(
            ok > 0 && errors > 0,
            "{file}: {ok} decoded, {errors} errors"
        );
    }
}
