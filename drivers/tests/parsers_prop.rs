//! Property tests of the text parsers over arbitrary input: never a panic, errors instead, and
//! what we write parses back to the same frame.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use proptest::prelude::*;
use wipcar_drivers::candump::{self, LogFrame};
use wipcar_drivers::socketcand::proto::{self, ClientMessage, MessageSplitter, ServerMessage};
use wipcar_drivers::{CanFrame, CanId};

fn any_frame() -> impl Strategy<Value = CanFrame> {
    (
        any::<bool>(),
        any::<u32>(),
        proptest::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(ext, id, data)| {
            let id = if ext {
                CanId::Extended(id & 0x1FFF_FFFF)
            } else {
                CanId::Standard((id & 0x7FF) as u16)
            };
            CanFrame::new(id, &data).unwrap()
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn splitter_and_parsers_never_panic_on_bytes(chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..80), 0..8)) {
        let mut s = MessageSplitter::new();
        for c in &chunks {
            s.extend(c);
            for _ in 0..64 {
                match s.next_message() {
                    Ok(Some(m)) => {
                        let m = m.to_string();
                        let _ = proto::parse_server(&m);
                        let _ = proto::parse_client(&m);
                    }
                    Ok(None) => break,
                    Err(_) => {}
                }
            }
            prop_assert!(s.buffered() <= proto::MAX_MESSAGE_LEN + 80 + 1);
        }
    }

    #[test]
    fn candump_reader_never_panics_on_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        match candump::read_log(&bytes[..], "bytes.log") {
            Ok(entries) => prop_assert!(entries.len() <= bytes.iter().filter(|b| **b == b'\n').count() + 1),
            Err(e) => prop_assert!(e.to_string().starts_with("bytes.log:"), "{}", e),
        }
    }

    #[test]
    fn parsers_never_panic_on_text(text in "\\PC{0,120}") {
        let _ = proto::parse_server(&text);
        let _ = proto::parse_client(&text);
        let _ = candump::parse_line(&text);
        let _ = candump::read_log(text.as_bytes(), "p.log");
    }

    #[test]
    fn socketcand_shaped_garbage_is_an_error_or_a_valid_frame(
        word in prop_oneof![Just("frame".to_string()), Just("send".to_string()), Just("error".to_string()), Just("open".to_string()), "[a-z]{1,8}"],
        toks in proptest::collection::vec("[0-9A-Fa-fxG.]{0,10}", 0..12),
    ) {
        let msg = format!("< {word} {} >", toks.join(" "));
        // whatever is accepted must mean exactly what our own writer would say for it
        if let Ok(ServerMessage::Frame { frame, timestamp }) = proto::parse_server(&msg) {
            let mut again = String::new();
            proto::write_frame(&mut again, &frame, timestamp);
            let reparsed = proto::parse_server(&again).unwrap();
            let same_frame = matches!(reparsed, ServerMessage::Frame { frame: f, .. } if f == frame);
            prop_assert!(same_frame, "{} -> {}", msg, again);
        }
        if let Ok(ClientMessage::Send(frame)) = proto::parse_client(&msg) {
            let mut again = String::new();
            proto::write_send(&mut again, &frame);
            prop_assert_eq!(proto::parse_client(&again).unwrap(), ClientMessage::Send(frame));
        }
    }

    #[test]
    fn candump_shaped_garbage_is_an_error_or_a_valid_entry(
        ts in "\\(?[0-9.]{0,14}\\)?", iface in "[a-z0-9]{0,6}", id in "[0-9A-F]{0,9}", sep in "#{0,2}", data in "[0-9A-FR._]{0,20}", dir in "( [RTX])?",
    ) {
        let line = format!("{ts} {iface} {id}{sep}{data}{dir}");
        if let Ok(Some(e)) = candump::parse_line(&line)
            && let LogFrame::Data(f) = e.frame
        {
            let mut again = String::new();
            candump::format_line(&mut again, e.timestamp, &e.iface, &f);
            let back = candump::parse_line(again.trim_end()).unwrap().unwrap();
            prop_assert_eq!(back.frame, LogFrame::Data(f));
            prop_assert_eq!(back.iface, e.iface);
            // the writer keeps microseconds, as candump does
            prop_assert_eq!(back.timestamp.as_micros(), e.timestamp.as_micros());
        }
    }

    #[test]
    fn written_frames_parse_back(frame in any_frame(), secs in 0u64..4_000_000_000, micros in 0u32..1_000_000) {
        let t = Duration::new(secs, micros * 1000);
        let mut s = String::new();
        proto::write_frame(&mut s, &frame, t);
        prop_assert_eq!(proto::parse_server(&s).unwrap(), ServerMessage::Frame { frame, timestamp: t });
        let mut s = String::new();
        proto::write_send(&mut s, &frame);
        prop_assert_eq!(proto::parse_client(&s).unwrap(), ClientMessage::Send(frame));
        let mut s = String::new();
        candump::format_line(&mut s, t, "can0", &frame);
        // The digit-by-digit writer gives what the formatting machinery gives.
        let data: String = frame.data().iter().map(|b| format!("{b:02X}")).collect();
        let reference = format!("({}.{:06}) can0 {}#{data}\n", t.as_secs(), t.subsec_micros(), frame.id());
        prop_assert_eq!(&s, &reference);
        let e = candump::parse_line(s.trim_end()).unwrap().unwrap();
        prop_assert_eq!(e.frame, LogFrame::Data(frame));
        prop_assert_eq!(e.timestamp, t);
    }

    #[test]
    fn a_stream_cut_anywhere_yields_the_same_messages(frames in proptest::collection::vec(any_frame(), 1..20), cuts in proptest::collection::vec(0usize..2000, 0..10)) {
        let mut text = String::new();
        for f in &frames {
            proto::write_frame(&mut text, f, Duration::from_micros(1));
        }
        let bytes = text.as_bytes();
        let mut points: Vec<usize> = cuts.into_iter().map(|c| c % (bytes.len() + 1)).collect();
        points.sort_unstable();
        let mut s = MessageSplitter::new();
        let mut got = Vec::new();
        let mut last = 0;
        for p in points.into_iter().chain([bytes.len()]) {
            s.extend(&bytes[last..p]);
            last = p;
            while let Some(m) = s.next_message().unwrap() {
                if let ServerMessage::Frame { frame, .. } = proto::parse_server(m).unwrap() {
                    got.push(frame);
                }
            }
        }
        prop_assert_eq!(got, frames);
    }
}
