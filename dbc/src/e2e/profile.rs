//! The E2E profiles a message can be protected with, chosen per message by configuration.
//!
//! Each profile fixes the CRC algorithm, how the Data ID enters it, the CRC's width and the
//! counter's range; where the CRC and the counter sit in the frame comes from the message's
//! `CHECKSUM` and `COUNTER` signals in the DBC (AUTOSAR's CRCOffset and CounterOffset).
//!
//! | profile | CRC | Data ID in the CRC | CRC, counter |
//! | --- | --- | --- | --- |
//! | `wipcar` | CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) | low byte, high byte, first | 8 bits; 4 bits, 0..=14 |
//! | `p01a` (AUTOSAR Profile 1, variant 1A) | CRC-8/GSM-A (poly 0x1D, start 0x00, no final XOR) | both bytes, low first (DataIDMode BOTH) | 8 bits; 4 bits, 0..=14 |
//! | `p01b` (1B) | the same | the low byte when the counter is even, the high byte when odd (ALT) | the same |
//! | `p01c` (1C) | the same | the low byte, then 0x00; the high byte's low nibble is sent in the frame's `DATA_ID_NIBBLE` signal (NIBBLE) | the same |
//! | `p05` (AUTOSAR Profile 5) | CRC-16/CCITT-FALSE (CRC-16/IBM-3740: poly 0x1021, init 0xFFFF) | both bytes, low first, after the data | 16 bits, little-endian; 8 bits, 0..=255 |
//!
//! Every profile's CRC covers the frame's bytes in order, except the CRC's own byte(s).
//! A message with no protection at all (`none` in the configuration: timeout only) has no
//! profile and no [`super::E2eLayout`].

use std::fmt;
use std::str::FromStr;

use crc::{CRC_8_GSM_A, CRC_8_SAE_J1850, CRC_16_IBM_3740, Crc};

/// The `wipcar` profile's CRC: CRC-8/SAE-J1850 as catalogued.
pub const WIPCAR_CRC: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);
/// AUTOSAR E2E Profile 1's CRC: `Crc_CalculateCRC8` (SAE J1850's polynomial) started at 0x00
/// with its final XOR undone, which is CRC-8/GSM-A.
pub const P01_CRC: Crc<u8> = Crc::<u8>::new(&CRC_8_GSM_A);
/// AUTOSAR E2E Profile 5's CRC: `Crc_CalculateCRC16`, CRC-16/CCITT-FALSE (CRC-16/IBM-3740).
pub const P05_CRC: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// How AUTOSAR E2E Profile 1 puts the 16-bit Data ID into the CRC (E2E_P01DataIDMode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum P01DataIdMode {
    /// Both bytes, low byte first (variant 1A).
    Both,
    /// The low byte with an even counter, the high byte with an odd one (variant 1B).
    Alt,
    /// The low byte, then 0x00; the high byte's low nibble is sent in the frame (variant 1C).
    /// The Data ID's top nibble must be 0.
    Nibble,
}

/// An E2E profile (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum E2eProfile {
    /// wipcar's own scheme (dbc/wipcar.dbc's messages): CRC-8/SAE-J1850 over both Data ID bytes
    /// and the data, a 4-bit counter 0..=14.
    Wipcar,
    /// AUTOSAR E2E Profile 1 with this Data ID mode.
    P01(P01DataIdMode),
    /// AUTOSAR E2E Profile 5: a 16-bit CRC, an 8-bit counter.
    P05,
}

impl E2eProfile {
    /// Every profile, by its configuration name.
    pub const ALL: [(&'static str, E2eProfile); 5] = [
        ("wipcar", E2eProfile::Wipcar),
        ("p01a", E2eProfile::P01(P01DataIdMode::Both)),
        ("p01b", E2eProfile::P01(P01DataIdMode::Alt)),
        ("p01c", E2eProfile::P01(P01DataIdMode::Nibble)),
        ("p05", E2eProfile::P05),
    ];

    /// The name the configuration uses.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, p)| *p == self)
            .map_or("?", |(n, _)| n)
    }

    /// The CRC's width in bits (8 or 16).
    pub fn crc_bits(self) -> u8 {
        match self {
            E2eProfile::Wipcar | E2eProfile::P01(_) => 8,
            E2eProfile::P05 => 16,
        }
    }

    /// The counter's width in bits (4 or 8).
    pub fn counter_bits(self) -> u8 {
        match self {
            E2eProfile::Wipcar | E2eProfile::P01(_) => 4,
            E2eProfile::P05 => 8,
        }
    }

    /// The largest counter value sent: the counter runs 0..=this and wraps to 0 (a 4-bit
    /// counter never sends 15, as AUTOSAR Profile 1 says).
    pub fn counter_max(self) -> u8 {
        match self {
            E2eProfile::Wipcar | E2eProfile::P01(_) => 14,
            E2eProfile::P05 => 255,
        }
    }
}

impl fmt::Display for E2eProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A profile name that is none of [`E2eProfile::ALL`] (nor [`super::NO_E2E`] where that is
/// accepted).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownProfile {
    /// The name given.
    pub name: String,
    /// Whether `none` would have been accepted there (the message says so).
    pub none_accepted: bool,
}

impl fmt::Display for UnknownProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = E2eProfile::ALL.iter().map(|(n, _)| *n).collect();
        write!(
            f,
            "unknown E2E profile {:?} (one of: {}{})",
            self.name,
            names.join(", "),
            if self.none_accepted {
                format!(", or {} for no E2E", super::NO_E2E)
            } else {
                String::new()
            }
        )
    }
}

impl std::error::Error for UnknownProfile {}

impl FromStr for E2eProfile {
    type Err = UnknownProfile;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(s))
            .map(|(_, p)| *p)
            .ok_or_else(|| UnknownProfile {
                name: s.to_owned(),
                none_accepted: false,
            })
    }
}

impl E2eProfile {
    /// A profile name, or [`super::NO_E2E`] (any case) for a message without E2E (`None`):
    /// what the `E2EProfile` attribute and the gateway's `[dbc.e2e]` accept.
    pub fn parse_or_none(s: &str) -> Result<Option<Self>, UnknownProfile> {
        if s.eq_ignore_ascii_case(super::NO_E2E) {
            return Ok(None);
        }
        s.parse()
            .map(Some)
            .map_err(|e: UnknownProfile| UnknownProfile {
                none_accepted: true,
                ..e
            })
    }

    /// The canonical name of a profile or of none (`parse_or_none`'s inverse).
    pub fn name_or_none(p: Option<Self>) -> &'static str {
        p.map_or(super::NO_E2E, Self::name)
    }
}
