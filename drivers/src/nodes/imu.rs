//! The IMU's driver: receives IMU_TILT and IMU_YAW.

use std::time::Duration;

use wipcar_dbc::{Database, E2eConfig, MessageCodec};

use super::channel::{MessageHealth, RxChannel};
use super::value_codes::ValueCodes;
use super::{FrameCheck, ImuNames, ImuStatus, Latest};
use crate::Error;
use crate::frame::{IdFilter, RxFrame};

/// IMU_TILT content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuTilt {
    /// IMU status.
    pub status: ImuStatus,
    /// Tilt angle \[rad\].
    pub tilt: f64,
    /// Tilt rate \[rad/s\].
    pub tilt_rate: f64,
    /// Longitudinal acceleration \[m/s^2\].
    pub long_accel: f64,
}

/// IMU_YAW content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuYaw {
    /// IMU status.
    pub status: ImuStatus,
    /// Heading, wrapped to [0, 2 pi) \[rad\] (unwrap on the receiving side).
    pub heading: f64,
    /// Yaw rate \[rad/s\].
    pub yaw_rate: f64,
}

/// The IMU (receives IMU_TILT and IMU_YAW).
#[derive(Debug, Clone)]
pub struct ImuNode {
    tilt: RxChannel<ImuTilt>,
    yaw: RxChannel<ImuYaw>,
    tilt_status: ValueCodes<ImuStatus>,
    yaw_status: ValueCodes<ImuStatus>,
    i_tilt: [usize; 4],
    i_yaw: [usize; 3],
}

impl ImuNode {
    /// Look up the messages and signals named in `names`.
    pub fn new(db: &Database, names: &ImuNames, e2e: E2eConfig) -> Result<Self, Error> {
        let tilt = RxChannel::new(db, &names.tilt_message, e2e)?;
        let yaw = RxChannel::new(db, &names.yaw_message, e2e)?;
        let i_tilt = [
            tilt.index(&names.status)?,
            tilt.index(&names.tilt)?,
            tilt.index(&names.tilt_rate)?,
            tilt.index(&names.long_accel)?,
        ];
        let i_yaw = [
            yaw.index(&names.status)?,
            yaw.index(&names.heading)?,
            yaw.index(&names.yaw_rate)?,
        ];
        let tilt_status = ValueCodes::new(&tilt.codec, i_tilt[0])?;
        let yaw_status = ValueCodes::new(&yaw.codec, i_yaw[0])?;
        Ok(ImuNode {
            tilt,
            yaw,
            tilt_status,
            yaw_status,
            i_tilt,
            i_yaw,
        })
    }

    /// Kernel/bus filters accepting this node's messages.
    pub fn filters(&self) -> [IdFilter; 2] {
        [
            IdFilter::exact(self.tilt.codec.id()),
            IdFilter::exact(self.yaw.codec.id()),
        ]
    }

    /// Feed one received frame.
    pub fn handle(&mut self, rx: &RxFrame) -> FrameCheck {
        let (st, i) = (&self.tilt_status, self.i_tilt);
        let tilt = self.tilt.accept(rx, |v| {
            Some(ImuTilt {
                status: st.decode(v[i[0]])?,
                tilt: v[i[1]],
                tilt_rate: v[i[2]],
                long_accel: v[i[3]],
            })
        });
        // Both messages see every frame: an IMU that sends tilt and heading in one message
        // feeds both.
        let (st, i) = (&self.yaw_status, self.i_yaw);
        let yaw = self.yaw.accept(rx, |v| {
            Some(ImuYaw {
                status: st.decode(v[i[0]])?,
                heading: v[i[1]],
                yaw_rate: v[i[2]],
            })
        });
        if tilt != FrameCheck::NotMine {
            tilt
        } else {
            yaw
        }
    }

    /// Apply E2E timeouts at `now` (call once per control cycle).
    pub fn poll(&mut self, now: Duration) {
        self.tilt.poll(now);
        self.yaw.poll(now);
    }

    /// Latest valid IMU_TILT.
    pub fn tilt(&self, now: Duration) -> Option<Latest<ImuTilt>> {
        self.tilt.latest(now)
    }

    /// Latest valid IMU_YAW.
    pub fn yaw(&self, now: Duration) -> Option<Latest<ImuYaw>> {
        self.yaw.latest(now)
    }

    /// E2E health of IMU_TILT.
    pub fn tilt_health(&self) -> MessageHealth {
        self.tilt.health()
    }

    /// E2E health of IMU_YAW.
    pub fn yaw_health(&self) -> MessageHealth {
        self.yaw.health()
    }

    /// The IMU_TILT codec (e.g. to recognise the trigger frame of the control loop).
    pub fn tilt_codec(&self) -> &MessageCodec {
        &self.tilt.codec
    }

    /// The IMU_YAW codec.
    pub fn yaw_codec(&self) -> &MessageCodec {
        &self.yaw.codec
    }
}
