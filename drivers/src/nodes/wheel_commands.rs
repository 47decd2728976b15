//! Both wheels' torque commands as the vehicle's DBC lays them out: one command message per
//! wheel (wipcar.dbc's `WHEEL_L_CMD` / `WHEEL_R_CMD`), or one message that carries both
//! torques, as many dual motor controllers take them. Either way one call builds every frame
//! of a cycle, each message once, so a shared frame always carries both wheels' values.

use wipcar_dbc::{CanFrame, CanId, Database, MessageCodec};

use super::channel::TxChannel;
use super::value_codes::ValueCodes;
use super::{WheelMode, WheelNames};
use crate::Error;

/// Where one wheel's command lives: its message (an index into the channels) and signals.
#[derive(Debug, Clone)]
struct Slot {
    channel: usize,
    mode: usize,
    torque: usize,
    mode_codes: ValueCodes<WheelMode>,
}

/// The frames of one command cycle: one per command message (1 or 2), left's message first.
/// Each frame is built on its own: a message that fails to encode does not take the other
/// wheel's frame with it (a torque-off still reaches the wheel whose frame built).
#[derive(Debug)]
pub struct CommandFrames {
    frames: [Option<Result<CanFrame, (String, Error)>>; 2],
}

impl CommandFrames {
    /// Each message's frame, or the message's name and why it did not build, in sending order.
    pub fn into_results(self) -> impl Iterator<Item = Result<CanFrame, (String, Error)>> {
        self.frames.into_iter().flatten()
    }
}

/// Builds both wheels' command frames. See the module documentation.
#[derive(Debug, Clone)]
pub struct WheelCommands {
    channels: Vec<TxChannel>,
    slots: [Slot; 2],
}

impl WheelCommands {
    /// Looks up both wheels' command messages and signals. When `left` and `right` name the
    /// same command message they share one frame; they must then name different torque
    /// signals (one signal cannot carry two torques). A shared mode signal is allowed: the
    /// gateway enables and disables both wheels together.
    pub fn new(db: &Database, left: &WheelNames, right: &WheelNames) -> Result<Self, Error> {
        let mut channels = vec![TxChannel::new(db, &left.command_message)?];
        let shared = left.command_message == right.command_message;
        if shared {
            if left.torque_req == right.torque_req {
                return Err(Error::Mapping {
                    message: left.command_message.clone(),
                    reason: format!(
                        "both wheels' torque request is signal {}: a command message shared by \
                         the wheels needs one torque signal per wheel",
                        left.torque_req
                    ),
                });
            }
        } else {
            channels.push(TxChannel::new(db, &right.command_message)?);
        }
        let slot = |channels: &[TxChannel], channel: usize, names: &WheelNames| {
            let ch = &channels[channel];
            let mode = ch.index(&names.mode)?;
            Ok::<_, Error>(Slot {
                channel,
                mode,
                torque: ch.index(&names.torque_req)?,
                mode_codes: ValueCodes::new(&ch.codec, mode)?,
            })
        };
        let slots = [
            slot(&channels, 0, left)?,
            slot(&channels, usize::from(!shared), right)?,
        ];
        Ok(WheelCommands { channels, slots })
    }

    /// True when both wheels' commands travel in one message.
    pub fn shared(&self) -> bool {
        self.channels.len() == 1
    }

    /// The command message of wheel `side` (0 = left, 1 = right).
    pub fn codec(&self, side: usize) -> &MessageCodec {
        &self.channels[self.slots[side.min(1)].channel].codec
    }

    /// The ids of the command messages (1 or 2), in sending order.
    pub fn ids(&self) -> impl Iterator<Item = CanId> + '_ {
        self.channels.iter().map(|c| c.codec.id())
    }

    /// Makes the next frame of `last`'s message follow it (its COUNTER plus one), for a second
    /// sender such as a watchdog's torque-off; a frame of another id changes nothing.
    pub fn follow(&mut self, last: &CanFrame) {
        for ch in &mut self.channels {
            if ch.codec.id() == last.id() {
                ch.follow(last);
            }
        }
    }

    /// The next cycle's frames, each torque clamped into its DBC range (a non-finite torque
    /// becomes 0), COUNTER and CHECKSUM filled; a frame that does not build names its message.
    /// Allocation-free.
    pub fn frames_saturating(&mut self, modes: [WheelMode; 2], torques: [f64; 2]) -> CommandFrames {
        for ((slot, mode), torque) in self.slots.iter().zip(modes).zip(torques) {
            let ch = &mut self.channels[slot.channel];
            ch.values[slot.mode] = slot.mode_codes.encode(mode);
            ch.set_saturating(slot.torque, torque);
        }
        let mut out = CommandFrames {
            frames: [None, None],
        };
        for (slot, ch) in out.frames.iter_mut().zip(&mut self.channels) {
            *slot = Some(ch.build().map_err(|e| (ch.codec.name().to_string(), e)));
        }
        out
    }
}
