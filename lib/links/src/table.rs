//! A run's links: the parameters of every directed link between its aircraft, and what each
//! link did with the samples sent over it.

use crate::{DropCause, Fate, Link, LinkParams};
use serde::Serialize;

/// One directed link whose parameters differ from the table's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkOverride {
    /// The sender.
    pub from: u32,
    /// The receiver.
    pub to: u32,
    /// Its parameters.
    pub params: LinkParams,
}

/// The links of a run: one set of parameters for every directed link between two aircraft,
/// overridden link by link, and the seed every draw derives from.
///
/// ```
/// use links::{LinkOverride, LinkParams, LinkTable};
/// let slow = LinkParams::new(0.5, 0.0, 0.0, None, None)?;
/// let table = LinkTable {
///     seed: 7,
///     default: LinkParams::new(0.1, 0.02, 0.05, None, None)?,
///     overrides: vec![LinkOverride { from: 0, to: 2, params: slow }],
/// };
/// assert_eq!(table.params(0, 2).latency_s(), 0.5);
/// assert_eq!(table.params(2, 0).latency_s(), 0.1);
/// let mut link = table.link(0, 1);
/// assert_eq!(link.params().loss(), 0.05);
/// # let _ = link.judge(0, 10.0);
/// # Ok::<(), links::LinkError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkTable {
    /// The run's seed of the link model.
    pub seed: u64,
    /// Every link's parameters unless overridden.
    pub default: LinkParams,
    /// Links with parameters of their own; where two name the same link, the later one holds.
    pub overrides: Vec<LinkOverride>,
}

impl LinkTable {
    /// The parameters of the link from `from` to `to`.
    pub fn params(&self, from: u32, to: u32) -> LinkParams {
        self.overrides
            .iter()
            .rev()
            .find(|o| o.from == from && o.to == to)
            .map_or(self.default, |o| o.params)
    }

    /// The link from `from` to `to`, ready to judge samples.
    pub fn link(&self, from: u32, to: u32) -> Link {
        Link::new(self.params(from, to), self.seed, from, to)
    }
}

/// What one directed link did with the samples sent over it. Plain numbers in a fixed layout:
/// a decentralized MPC's cycle record carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[repr(C)]
pub struct LinkCount {
    /// Samples sent.
    pub sent: u64,
    /// Samples the model let through (they arrive after their delay).
    pub delivered: u64,
    /// Dropped by independent loss.
    pub dropped_loss: u64,
    /// Dropped by the burst chain.
    pub dropped_burst: u64,
    /// Dropped because the receiver was out of range.
    pub dropped_range: u64,
    /// Arrived after a newer sample of the same sender had been used: never used.
    pub superseded: u64,
    /// Sent but never received, by the transport under the model (a lost sample, not a drop).
    pub lost: u64,
}

impl LinkCount {
    /// Counts one sample sent and its fate.
    pub fn count(&mut self, fate: &Fate) {
        self.sent += 1;
        match fate {
            Fate::Delivered { .. } => self.delivered += 1,
            Fate::Dropped(DropCause::Loss) => self.dropped_loss += 1,
            Fate::Dropped(DropCause::Burst) => self.dropped_burst += 1,
            Fate::Dropped(DropCause::OutOfRange) => self.dropped_range += 1,
        }
    }

    /// Samples the model dropped, for any cause.
    pub fn dropped(&self) -> u64 {
        self.dropped_loss + self.dropped_burst + self.dropped_range
    }
}
