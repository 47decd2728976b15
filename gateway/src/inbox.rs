//! What reaches the control loop from outside it (ground stations, signals), delivered so that
//! nothing that matters is lost:
//! - **requests** (arm, disarm, e-stop, reset), each with its reply, go through a bounded queue:
//!   when it is full the sender is told at once (the ground station gets TEMPORARILY_REJECTED
//!   and retries), so a request is answered or refused, never dropped unseen;
//! - **states** (the ground link lost or back, with its disarm action; the remote setpoint) are
//!   a cell holding the latest value: a newer value replaces an older one, and the loop reads
//!   the cell every turn, so a loss of the link is acted on however many messages came before
//!   it (a queue that was full would have dropped it).
//!
//! The loop drains both without blocking ([`Inbox::drain`]): `try_recv` on the queue, and a
//! `try_lock` of the cell, which only the sender's short writes can hold.

use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::control_cycle::{ControlCore, RemoteDrive};
use crate::control_thread::ControlEvent;
use crate::supervisor::Request;

#[derive(Debug, Default, Clone, Copy)]
struct Ground {
    /// Bumped on every write: the loop applies the cell when it changed.
    seq: u64,
    link_lost: bool,
    /// The link-loss action asks for a (forced) disarm, not yet carried out.
    disarm_pending: bool,
    remote: Option<RemoteDrive>,
}

/// The sending side (the MAVLink bridge, signal handlers).
#[derive(Debug, Clone)]
pub struct Outbox {
    requests: SyncSender<ControlEvent>,
    ground: Arc<Mutex<Ground>>,
}

/// The loop's side.
#[derive(Debug)]
pub struct Inbox {
    requests: Receiver<ControlEvent>,
    ground: Arc<Mutex<Ground>>,
    seen: u64,
}

/// An inbox whose request queue holds `capacity` requests.
pub fn inbox(capacity: usize) -> (Outbox, Inbox) {
    let (tx, rx) = sync_channel(capacity);
    let ground = Arc::new(Mutex::new(Ground::default()));
    (
        Outbox {
            requests: tx,
            ground: ground.clone(),
        },
        Inbox {
            requests: rx,
            ground,
            seen: 0,
        },
    )
}

impl Outbox {
    /// Queues a request; false when the queue is full or the loop is gone (the caller answers
    /// the request itself).
    pub fn request(&self, ev: ControlEvent) -> bool {
        match self.requests.try_send(ev) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
        }
    }

    fn write(&self, f: impl FnOnce(&mut Ground)) {
        let mut g = self.ground.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut g);
        g.seq = g.seq.wrapping_add(1);
    }

    /// The ground link lost (with `disarm`: the configured link-loss action is a forced
    /// disarm) or back.
    pub fn set_link_lost(&self, lost: bool, disarm: bool) {
        self.write(|g| {
            g.link_lost = lost;
            // Sticky until the loop carries it out: a loss and a regain within one turn of the
            // loop still disarm, as the configured action says.
            g.disarm_pending |= lost && disarm;
        });
    }

    /// The remote setpoint, or its release.
    pub fn set_remote(&self, sp: Option<RemoteDrive>) {
        self.write(|g| g.remote = sp);
    }
}

impl Inbox {
    /// Applies, at `now`, every queued request (each answered on its reply channel) and the
    /// ground state when it changed. Never blocks.
    pub fn drain(&mut self, core: &mut ControlCore, now: Duration) {
        while let Ok(ev) = self.requests.try_recv() {
            crate::control_thread::apply_event(core, now, ev);
        }
        let Ok(mut g) = self.ground.try_lock() else {
            return; // being written: next turn
        };
        if g.seq == self.seen {
            return;
        }
        self.seen = g.seq;
        core.set_link_lost(g.link_lost);
        core.set_remote(g.remote);
        if std::mem::take(&mut g.disarm_pending) {
            match core.request(now, Request::Disarm { force: true }) {
                Ok(s) => {
                    tracing::warn!(state = %s, "ground link lost: disarmed (link-loss action)")
                }
                Err(r) => tracing::warn!(reason = %r, "ground link lost: disarm not possible"),
            }
        }
    }
}
