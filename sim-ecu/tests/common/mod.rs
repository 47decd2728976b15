//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::time::Duration;

use wipcar_dbc::{CanFrame, CanId, Database, E2eCheck, E2eConfig, E2eReceiver, MessageCodec};

/// The vehicle's frames as a gateway receives them: per message an E2E receiver and the times
/// of its frames. Every frame must decode with the DBC and pass the E2E check.
pub struct Streams {
    /// Per frame id: the message's receiver and its frames' times.
    pub rx: HashMap<CanId, (E2eReceiver, Vec<Duration>)>,
    /// The last frame's decoded signals.
    pub buf: Vec<f64>,
}

impl Streams {
    /// No frame yet.
    pub fn new(db: &Database) -> Self {
        Streams {
            rx: HashMap::new(),
            buf: vec![0.0; db.max_signal_count()],
        }
    }

    /// Decodes `frame` into [`Streams::buf`], checks it (it must be E2E `Ok`) and records its
    /// time `at`; returns its message.
    pub fn accept<'d>(
        &mut self,
        db: &'d Database,
        frame: &CanFrame,
        at: Duration,
    ) -> &'d MessageCodec {
        let codec = db.message_by_id(frame.id()).unwrap();
        codec.decode(frame, &mut self.buf).unwrap();
        let (r, times) = self.rx.entry(frame.id()).or_insert_with(|| {
            (
                E2eReceiver::new(codec, E2eConfig::default()).unwrap(),
                Vec::new(),
            )
        });
        assert_eq!(
            r.check(frame, at),
            E2eCheck::Ok,
            "{} at {at:?}: lost or bad",
            codec.name()
        );
        times.push(at);
        codec
    }
}
