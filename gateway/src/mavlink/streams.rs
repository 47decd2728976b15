//! Telemetry streams and their rates: the defaults a ground station expects, changed by
//! MAV_CMD_SET_MESSAGE_INTERVAL (per message) and the legacy REQUEST_DATA_STREAM (per group, as
//! MAVProxy sends on connect). Rates are global: every link gets the same streams.

use std::time::Duration;

/// A periodic message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// HEARTBEAT (0).
    Heartbeat,
    /// SYS_STATUS (1).
    SysStatus,
    /// SYSTEM_TIME (2).
    SystemTime,
    /// ATTITUDE (30).
    Attitude,
    /// LOCAL_POSITION_NED (32).
    LocalPositionNed,
    /// VFR_HUD (74).
    VfrHud,
    /// NAMED_VALUE_FLOAT (251), one message per controller internal.
    NamedValueFloat,
    /// ACTUATOR_OUTPUT_STATUS (375), the wheel torques.
    ActuatorOutputStatus,
}

impl Stream {
    /// Every stream, in table order.
    pub const ALL: [Stream; 8] = [
        Stream::Heartbeat,
        Stream::SysStatus,
        Stream::SystemTime,
        Stream::Attitude,
        Stream::LocalPositionNed,
        Stream::VfrHud,
        Stream::NamedValueFloat,
        Stream::ActuatorOutputStatus,
    ];

    /// MAVLink message id.
    pub fn message_id(self) -> u32 {
        match self {
            Stream::Heartbeat => 0,
            Stream::SysStatus => 1,
            Stream::SystemTime => 2,
            Stream::Attitude => 30,
            Stream::LocalPositionNed => 32,
            Stream::VfrHud => 74,
            Stream::NamedValueFloat => 251,
            Stream::ActuatorOutputStatus => 375,
        }
    }

    /// The stream for a message id.
    pub fn from_message_id(id: u32) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.message_id() == id)
    }

    /// Default rate, Hz.
    pub fn default_hz(self) -> f64 {
        match self {
            Stream::Heartbeat | Stream::SysStatus | Stream::SystemTime => 1.0,
            Stream::Attitude => 10.0,
            Stream::LocalPositionNed | Stream::VfrHud | Stream::ActuatorOutputStatus => 4.0,
            Stream::NamedValueFloat => 2.0,
        }
    }

    /// The legacy MAV_DATA_STREAM group the stream belongs to (ArduPilot's grouping;
    /// HEARTBEAT belongs to none).
    pub fn data_stream(self) -> Option<u8> {
        match self {
            Stream::Heartbeat => None,
            Stream::SysStatus => Some(2), // EXTENDED_STATUS
            Stream::NamedValueFloat | Stream::ActuatorOutputStatus => Some(4), // RAW_CONTROLLER
            Stream::LocalPositionNed => Some(6), // POSITION
            Stream::Attitude => Some(10), // EXTRA1
            Stream::VfrHud => Some(11),   // EXTRA2
            Stream::SystemTime => Some(12), // EXTRA3
        }
    }
}

/// Shortest interval accepted (200 Hz).
pub const MIN_INTERVAL: Duration = Duration::from_millis(5);

/// The current interval and next due time of every stream.
#[derive(Debug, Clone)]
pub struct StreamTable {
    interval: [Option<Duration>; 8],
    due: [Duration; 8],
}

impl Default for StreamTable {
    fn default() -> Self {
        StreamTable {
            interval: Stream::ALL.map(|s| Some(Duration::from_secs_f64(1.0 / s.default_hz()))),
            due: [Duration::ZERO; 8],
        }
    }
}

fn slot(s: Stream) -> usize {
    Stream::ALL.iter().position(|x| *x == s).unwrap_or(0)
}

impl StreamTable {
    /// Current interval (`None` = disabled).
    pub fn interval(&self, s: Stream) -> Option<Duration> {
        self.interval[slot(s)]
    }

    /// Set the interval (`None` disables; `Some` is raised to [`MIN_INTERVAL`]). The stream is
    /// due at once so the new rate starts now.
    pub fn set_interval(&mut self, s: Stream, interval: Option<Duration>, now: Duration) {
        let i = slot(s);
        self.interval[i] = interval.map(|d| d.max(MIN_INTERVAL));
        self.due[i] = now;
    }

    /// Back to the default rate.
    pub fn reset(&mut self, s: Stream, now: Duration) {
        self.set_interval(s, Some(Duration::from_secs_f64(1.0 / s.default_hz())), now);
    }

    /// REQUEST_DATA_STREAM: set every stream of group `id` (0 = all) to `hz`, or stop them.
    /// Returns how many streams it touched (0 = unknown group). HEARTBEAT is never stopped.
    pub fn request_data_stream(&mut self, id: u8, hz: u16, start: bool, now: Duration) -> usize {
        let mut n = 0;
        for s in Stream::ALL {
            let Some(group) = s.data_stream() else {
                continue;
            };
            if id == 0 || id == group {
                let iv = (start && hz > 0).then(|| Duration::from_secs_f64(1.0 / f64::from(hz)));
                self.set_interval(s, iv, now);
                n += 1;
            }
        }
        n
    }

    /// Streams due at `now` (their next due time moves one interval on; a stream that fell
    /// more than one interval behind restarts from `now`, so a stall does not cause a burst).
    pub fn due(&mut self, now: Duration, out: &mut Vec<Stream>) {
        for (i, s) in Stream::ALL.into_iter().enumerate() {
            let Some(iv) = self.interval[i] else { continue };
            if self.due[i] <= now {
                out.push(s);
                self.due[i] += iv;
                if self.due[i] <= now {
                    self.due[i] = now + iv;
                }
            }
        }
    }

    /// When the next stream is due (`None` if every stream is off).
    pub fn next_due(&self) -> Option<Duration> {
        (0..8)
            .filter(|i| self.interval[*i].is_some())
            .map(|i| self.due[i])
            .min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(t: &mut StreamTable, s: Stream, secs: f64) -> usize {
        let mut n = 0;
        let mut v = Vec::new();
        let mut now = Duration::ZERO;
        while now < Duration::from_secs_f64(secs) {
            v.clear();
            t.due(now, &mut v);
            n += v.iter().filter(|x| **x == s).count();
            now += Duration::from_millis(1);
        }
        n
    }

    #[test]
    fn default_rates_and_changes() {
        let mut t = StreamTable::default();
        assert_eq!(count(&mut t, Stream::Attitude, 2.0), 20);
        let mut t = StreamTable::default();
        t.set_interval(
            Stream::Attitude,
            Some(Duration::from_millis(20)),
            Duration::ZERO,
        );
        assert_eq!(count(&mut t, Stream::Attitude, 2.0), 100);
        t.set_interval(Stream::Attitude, None, Duration::ZERO);
        assert_eq!(t.interval(Stream::Attitude), None);
        t.set_interval(
            Stream::Attitude,
            Some(Duration::from_micros(10)),
            Duration::ZERO,
        );
        assert_eq!(t.interval(Stream::Attitude), Some(MIN_INTERVAL));
    }

    #[test]
    fn legacy_groups() {
        let mut t = StreamTable::default();
        assert_eq!(t.request_data_stream(0, 4, true, Duration::ZERO), 7);
        assert_eq!(
            t.interval(Stream::Attitude),
            Some(Duration::from_millis(250))
        );
        assert!(t.interval(Stream::Heartbeat).is_some());
        assert_eq!(t.request_data_stream(10, 0, false, Duration::ZERO), 1);
        assert_eq!(t.interval(Stream::Attitude), None);
        assert_eq!(t.request_data_stream(99, 4, true, Duration::ZERO), 0);
    }
}
