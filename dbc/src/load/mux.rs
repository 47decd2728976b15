//! The multiplexing tree of one message, built by cantools' rules (its DBC loader and
//! `Message._create_codec`), and the layout warnings of each node.
//!
//! - A message with exactly one signal marked `M` or `mNM` has that message multiplexor: `mN`
//!   signals are selected by its value N (plus any `SG_MUL_VAL_` ranges naming them under it).
//! - Otherwise each marked signal's multiplexor is the one `SG_MUL_VAL_` names for it (the `N`
//!   of `mN` is then ignored); a marked signal with none is always present.
//! - A node holds the signals of one multiplexor value; a multiplexor's values are those of its
//!   signals and of its value table; any other value makes the frame a decode error.

use std::collections::{BTreeSet, HashMap, HashSet};

use can_dbc::{Dbc, Message};

use crate::codec::{ByteOrder, Multiplex, MuxNode, MuxTree, SignalCodec, SlicePos};
use crate::warning::{LoadWarning, WarningKind};

/// How one signal hangs in the tree.
struct Place {
    /// The multiplexor that selects it (`usize::MAX`: a name no signal has, never decoded).
    parent: Option<usize>,
    /// The multiplexor values that select it.
    ids: Option<BTreeSet<i64>>,
    /// `M` or `mNM`.
    is_mux: bool,
}

/// Deepest multiplexor nesting accepted.
const MAX_DEPTH: usize = 32;

/// Builds the tree; records overlap and multiplexing warnings through `warn`.
pub(super) fn build_tree(
    dbc: &Dbc,
    m: &Message,
    signals: &[SignalCodec],
    in_frame: &[bool],
    warnings: &mut Vec<LoadWarning>,
    warn: &dyn Fn(WarningKind, Option<&str>, String) -> LoadWarning,
) -> Result<MuxTree, String> {
    let places = places(dbc, m, signals, warnings, warn);
    let mut b = Builder {
        signals,
        places: &places,
        in_frame,
        nodes: Vec::new(),
        memo: HashMap::new(),
        pairs: HashSet::new(),
        warnings,
        warn,
    };
    b.node(None, None, 0)?;
    let pos = signals
        .iter()
        .map(|s| SlicePos::new(u64::from(s.start_bit), u64::from(s.len), s.byte_order))
        .collect();
    Ok(MuxTree {
        nodes: b.nodes,
        pos,
    })
}

/// Each signal's multiplexor and values, as cantools' DBC loader assigns them.
fn places(
    dbc: &Dbc,
    m: &Message,
    signals: &[SignalCodec],
    warnings: &mut Vec<LoadWarning>,
    warn: &dyn Fn(WarningKind, Option<&str>, String) -> LoadWarning,
) -> Vec<Place> {
    let index: HashMap<&str, usize> = signals
        .iter()
        .enumerate()
        .map(|(i, s)| (&*s.name, i))
        .collect();
    let is_mux = |s: &SignalCodec| {
        matches!(
            s.multiplex,
            Multiplex::Multiplexor | Multiplex::MultiplexedMultiplexor(_)
        )
    };
    let muxes: Vec<usize> = (0..signals.len())
        .filter(|&i| is_mux(&signals[i]))
        .collect();
    let message_mux = (muxes.len() == 1).then(|| muxes[0]);
    let ext_count = dbc
        .extended_multiplex
        .iter()
        .filter(|x| x.message_id == m.id)
        .count();
    let by_switch = mul_val_table(dbc, m);
    let mut switch_of: HashMap<&str, &str> = HashMap::new();
    for (switch, names) in &by_switch {
        for name in names.keys() {
            switch_of.insert(name, switch);
        }
    }
    let nested = signals
        .iter()
        .any(|s| matches!(s.multiplex, Multiplex::MultiplexedMultiplexor(_)));
    let orphans = muxes.is_empty()
        && signals
            .iter()
            .any(|s| matches!(s.multiplex, Multiplex::Multiplexed(_)));
    if ext_count > 0 || muxes.len() > 1 || nested || orphans {
        let what = if orphans {
            "multiplexed signals (mN) without a multiplexor (M): they are decoded as plain signals, as in cantools".to_owned()
        } else {
            format!(
                "extended multiplexing ({} SG_MUL_VAL_ entries, {} multiplexors): decoded as cantools decodes it, from byte slices",
                ext_count,
                muxes.len()
            )
        };
        warnings.push(warn(WarningKind::Multiplexing, None, what));
    }

    signals
        .iter()
        .map(|s| {
            let marked = s.multiplex != Multiplex::Plain;
            let name = &*s.name;
            let parent_name: Option<&str> = if !marked {
                None
            } else {
                match message_mux {
                    None => switch_of.get(name).copied(),
                    Some(mm) if &*signals[mm].name != name => Some(&*signals[mm].name),
                    Some(_) => None,
                }
            };
            let mut ids = BTreeSet::new();
            let switch = match message_mux {
                Some(mm) => {
                    if let (true, Multiplex::Multiplexed(n)) = (marked, s.multiplex) {
                        ids.insert(n as i64);
                    }
                    Some(&*signals[mm].name)
                }
                None => switch_of.get(name).copied(),
            };
            if let Some(sw) = switch
                && let Some((_, names)) = by_switch.iter().find(|(s, _)| *s == sw)
                && let Some(more) = names.get(name)
            {
                ids.extend(more.iter().copied());
            }
            Place {
                parent: parent_name.map(|p| index.get(p).copied().unwrap_or(usize::MAX)),
                ids: (!ids.is_empty()).then_some(ids),
                is_mux: is_mux(s),
            }
        })
        .collect()
}

/// A switch's `SG_MUL_VAL_` entries of message `m`: switch name -> signal name -> values
/// (later entries win), switches in the order first named.
type MulValTable<'a> = Vec<(&'a str, HashMap<&'a str, BTreeSet<i64>>)>;

fn mul_val_table<'a>(dbc: &'a Dbc, m: &Message) -> MulValTable<'a> {
    let mut by_switch: MulValTable<'a> = Vec::new();
    for x in dbc
        .extended_multiplex
        .iter()
        .filter(|x| x.message_id == m.id)
    {
        let ids: BTreeSet<i64> = x
            .mappings
            .iter()
            .flat_map(|r| r.min_value as i64..=r.max_value as i64)
            .take(1 << 20)
            .collect();
        let k = match by_switch
            .iter()
            .position(|(s, _)| *s == x.multiplexor_signal_name)
        {
            Some(k) => k,
            None => {
                by_switch.push((&x.multiplexor_signal_name, HashMap::new()));
                by_switch.len() - 1
            }
        };
        by_switch[k].1.insert(&x.signal_name, ids);
    }
    by_switch
}

struct Builder<'a> {
    signals: &'a [SignalCodec],
    places: &'a [Place],
    in_frame: &'a [bool],
    nodes: Vec<MuxNode>,
    /// Signal set -> node, so that multiplexor values selecting the same signals share a node.
    memo: HashMap<Vec<u32>, u32>,
    /// Overlapping pairs already reported.
    pairs: HashSet<(usize, usize)>,
    warnings: &'a mut Vec<LoadWarning>,
    warn: &'a dyn Fn(WarningKind, Option<&str>, String) -> LoadWarning,
}

impl Builder<'_> {
    fn node(
        &mut self,
        parent: Option<usize>,
        id: Option<i64>,
        depth: usize,
    ) -> Result<u32, String> {
        if depth > MAX_DEPTH {
            return Err(format!("multiplexors nested deeper than {MAX_DEPTH}"));
        }
        let members: Vec<u32> = (0..self.signals.len())
            .filter(|&i| {
                let p = &self.places[i];
                p.parent == parent
                    && id.is_none_or(|v| p.ids.as_ref().is_some_and(|ids| ids.contains(&v)))
            })
            .map(|i| i as u32)
            .collect();
        if let Some(&n) = self.memo.get(&members) {
            return Ok(n);
        }
        let me = self.nodes.len() as u32;
        self.nodes.push(MuxNode::default());
        self.memo.insert(members.clone(), me);
        let broken = self.check_layout(&members);
        let mut muxes = Vec::new();
        for &i in &members {
            let i = i as usize;
            if !self.places[i].is_mux {
                continue;
            }
            let mut values: BTreeSet<i64> = BTreeSet::new();
            for p in self.places.iter().filter(|p| p.parent == Some(i)) {
                if let Some(ids) = &p.ids {
                    values.extend(ids.iter().copied());
                }
            }
            values.extend(self.signals[i].values.iter().map(|(v, _)| *v));
            // A multiplexor that selects nothing and has no value table takes any value
            // (cantools gives it no branches at all).
            if values.is_empty() {
                continue;
            }
            let mut children = Vec::with_capacity(values.len());
            for v in values {
                children.push((v, self.node(Some(i), Some(v), depth + 1)?));
            }
            muxes.push((i as u32, children));
        }
        let n = &mut self.nodes[me as usize];
        n.signals = members;
        n.broken = broken;
        n.muxes = muxes;
        Ok(me)
    }

    /// Overlap warnings of one node; true when cantools cannot unpack it (two signals of one
    /// byte order overlap, or a signal runs past the frame).
    fn check_layout(&mut self, members: &[u32]) -> bool {
        let bits: Vec<[u64; 8]> = members
            .iter()
            .map(|&i| self.signals[i as usize].frame_bits())
            .collect();
        let mut broken = members.iter().any(|&i| !self.in_frame[i as usize]);
        for (x, &a) in members.iter().enumerate() {
            for (y, &b) in members.iter().enumerate().take(x) {
                if !bits[x].iter().zip(&bits[y]).any(|(p, q)| p & q != 0) {
                    continue;
                }
                let (sa, sb) = (&self.signals[a as usize], &self.signals[b as usize]);
                let same = sa.byte_order == sb.byte_order;
                broken |= same;
                if !self.pairs.insert((a as usize, b as usize)) {
                    continue;
                }
                let reason = if same {
                    format!(
                        "overlaps signal {} in the same byte order: cantools cannot unpack such frames, every one is a decode error",
                        sb.name
                    )
                } else {
                    format!(
                        "overlaps signal {} ({} vs {}): both decode from the shared bits, as in cantools",
                        sb.name,
                        order_name(sa.byte_order),
                        order_name(sb.byte_order)
                    )
                };
                let w = (self.warn)(WarningKind::Overlap, Some(&sa.name), reason);
                self.warnings.push(w);
            }
        }
        broken
    }
}

fn order_name(o: ByteOrder) -> &'static str {
    match o {
        ByteOrder::Intel => "Intel",
        ByteOrder::Motorola => "Motorola",
    }
}
